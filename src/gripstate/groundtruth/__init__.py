"""Ground truth from AprilTag camera images (seed paper, section III-C).

Stages: ``camera`` (calibration as data), ``apriltag`` (tag layout, detection, per-tag pose),
``angles`` (joint angles from tag rotations, two-camera fusion), ``label`` (per-frame angles of
a recording aligned onto a dataset's sensor rows). ``synthetic`` renders tags for tests.
OpenCV is imported inside the functions that need it.
"""
