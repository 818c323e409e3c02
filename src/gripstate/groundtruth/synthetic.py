"""Synthetic AprilTag images of a planar finger rig, for tests and the accuracy study.

A tiny renderer, independent of the MuJoCo simulator: each tag is a textured square plate at a
known 3D pose, projected through a distortion-free pinhole camera (``cv2.projectPoints``) and
drawn with ``cv2.warpPerspective`` at ``SUPERSAMPLE`` times the resolution, then averaged down
(``INTER_AREA``) so edges carry sub-pixel information like a real sensor; Gaussian blur and
noise follow. The world frame is the palm frame of the rig: the fingers move in the world x-y
plane, every joint axis and every tag normal is world +z.

``python -m gripstate.groundtruth.synthetic`` prints the accuracy study quoted in
``docs/groundtruth.md``; ``--json docs/results/groundtruth_synthetic.json`` writes the file its
table is generated from (``docs/update_numbers.py``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np

from gripstate.groundtruth.apriltag import PALM, TagLayout, TagObservation, tag_image
from gripstate.groundtruth.camera import Camera
from gripstate.hand import Hand

__all__ = [
    "SUPERSAMPLE",
    "PlacedTag",
    "look_at_camera",
    "finger_rig_poses",
    "render_tags",
    "occlude",
    "accuracy_study",
]

SUPERSAMPLE = 3
CALIBRATION_FRAMES = 3  # most frames at the known pose the study calibrates from (1 if enough)
MARGIN_BITS = 1  # white quiet zone of the rendered plates, in tag bits


@dataclass(frozen=True)
class PlacedTag:
    """A tag at a pose in the world: R (3, 3) tag -> world, t_m (3,) centre, size_m edge."""

    id: int
    R: np.ndarray
    t_m: np.ndarray
    size_m: float


def look_at_camera(
    eye_m: tuple[float, float, float],
    target_m: tuple[float, float, float] = (0.0, 0.0, 0.0),
    image_size: tuple[int, int] = (1280, 720),
    focal_px: float = 1000.0,
    name: str = "synthetic",
    up: tuple[float, float, float] = (0.0, 1.0, 0.0),
) -> Camera:
    """A distortion-free camera at ``eye_m`` looking at ``target_m`` with world extrinsics."""
    eye, target = np.asarray(eye_m, float), np.asarray(target_m, float)
    z = target - eye
    z /= np.linalg.norm(z)
    x = np.cross(z, np.asarray(up, float))  # image x; image y points down (OpenCV)
    x /= np.linalg.norm(x)
    y = np.cross(z, x)
    R_world_camera = np.stack([x, y, z], axis=1)
    w, h = image_size
    K = np.array([[focal_px, 0, (w - 1) / 2], [0, focal_px, (h - 1) / 2], [0, 0, 1.0]])
    return Camera(K, np.zeros(5), image_size, R_world_camera, eye, name=name)


def _rz(angle_rad: float) -> np.ndarray:
    c, s = math.cos(angle_rad), math.sin(angle_rad)
    return np.array([[c, -s, 0], [s, c, 0], [0, 0, 1.0]])


def finger_rig_poses(
    hand: Hand,
    q_rad: np.ndarray,
    layout: TagLayout,
    true_offsets_deg: dict[int, float],
    finger_base_m: dict[str, tuple[float, float]] | None = None,
) -> list[PlacedTag]:
    """World poses of every tag of ``layout`` for joint angles ``q_rad`` (F, J), radians.

    Finger f is a planar chain from its base (``finger_base_m``, default spaced along x),
    pointing +y when open, with link k of length ``Joint.link_length_m``. Closing turns links by
    ``layout.finger_sign[f]`` times the joint angle about +z. A tag sits at the middle of its
    link (palm tags 30 mm below the finger bases), its x axis at ``true_offsets_deg[id]`` from
    the link direction. Tags of link k are lifted 1 mm per link along +z, so later links lie on
    top where plates overlap.
    """
    if finger_base_m is None:
        # Fingers that close toward -x (sign +1) to the left of those closing toward +x, so
        # that no finger curls over another; 16 cm apart, centred on x = 0.
        order = sorted(hand.fingers, key=lambda f: -layout.finger_sign[f.name])
        n = len(order)
        finger_base_m = {f.name: (0.16 * (i - (n - 1) / 2), 0.0) for i, f in enumerate(order)}
    bases = finger_base_m
    frames: dict[tuple[str | None, int], tuple[np.ndarray, np.ndarray]] = {}
    palm_centre = np.array([np.mean([b[0] for b in bases.values()]), -0.03, 0.0])
    frames[(None, PALM)] = (np.eye(3), palm_centre)
    for i, f in enumerate(hand.fingers):
        s = layout.finger_sign[f.name]
        p = np.array([*bases[f.name], 0.0])
        frames[(f.name, PALM)] = (np.eye(3), np.array([p[0], -0.03, 0.0]))
        heading = math.pi / 2
        for k, joint in enumerate(f.joints, start=1):
            heading += s * float(q_rad[i, k - 1])
            d = np.array([math.cos(heading), math.sin(heading), 0.0])
            centre = p + 0.5 * joint.link_length_m * d + np.array([0, 0, 0.001 * k])
            frames[(f.name, k)] = (_rz(heading - math.pi / 2), centre)
            p = p + joint.link_length_m * d
    out = []
    for t in layout.tags:
        key = (t.finger, t.link) if t.link != PALM or t.finger is not None else (None, PALM)
        R_link, centre = frames[key]
        R = R_link @ _rz(math.radians(true_offsets_deg.get(t.id, 0.0)))
        out.append(PlacedTag(t.id, R, centre, layout.size_of(t.id)))
    return out


def render_tags(
    tags: list[PlacedTag],
    camera: Camera,
    rng: np.random.Generator | None = None,
    noise_std: float = 2.0,
    blur_sigma_px: float = 0.6,
    background: int = 110,
) -> np.ndarray:
    """Grey (H, W) uint8 image of ``tags`` seen by ``camera`` (its extrinsics, no distortion).

    Tags are drawn far to near, so nearer plates cover farther ones. Noise is Gaussian with
    ``noise_std`` grey levels, drawn from ``rng`` (seeded by the caller).
    """
    import cv2

    s = SUPERSAMPLE
    w, h = camera.image_size
    assert camera.R_world_camera is not None and camera.t_world_camera_m is not None
    R_cw = camera.R_world_camera.T
    t_cw = -R_cw @ camera.t_world_camera_m
    depth = [float((R_cw @ t.t_m + t_cw)[2]) for t in tags]
    quads = []  # (texture, 4 projected plate corners in full-resolution pixels), far to near
    for tag in [tags[i] for i in np.argsort(depth)[::-1]]:
        half = tag.size_m * (8 + 2 * MARGIN_BITS) / 8 / 2
        plate = np.array([[-half, half, 0], [half, half, 0], [half, -half, 0], [-half, -half, 0]])
        cam = (plate @ tag.R.T + tag.t_m) @ R_cw.T + t_cw
        if np.all(cam[:, 2] > 0.01):
            quads.append(
                (tag, cam[:, :2] / cam[:, 2:] @ np.diag(camera.K[[0, 1], [0, 1]]) + camera.K[:2, 2])
            )
    img = np.full((h, w), float(background), np.float32)
    if quads:
        # Supersample only the box holding the tags; the rest is flat background.
        allp = np.concatenate([q for _, q in quads])
        bx0, by0 = np.maximum(np.floor(allp.min(axis=0)).astype(int) - 3, 0)
        bx1, by1 = np.minimum(np.ceil(allp.max(axis=0)).astype(int) + 3, [w, h])
        if bx1 > bx0 and by1 > by0:
            canvas = np.full(((by1 - by0) * s, (bx1 - bx0) * s), float(background), np.float32)
            for tag, q in quads:
                # full-res x -> supersampled box x: s * (x - bx0) + (s - 1) / 2
                hi = s * (q - [bx0, by0]) + (s - 1) / 2
                _draw_tag(canvas, tag, hi)
            img[by0:by1, bx0:bx1] = cv2.resize(
                canvas, (bx1 - bx0, by1 - by0), interpolation=cv2.INTER_AREA
            )
    if blur_sigma_px > 0:
        img = cv2.GaussianBlur(img, (0, 0), blur_sigma_px)
    if noise_std > 0:
        rng = rng if rng is not None else np.random.default_rng(0)
        img = img + np.float32(noise_std) * rng.standard_normal(img.shape, dtype=np.float32)
    return np.clip(np.rint(img), 0, 255).astype(np.uint8)


def _draw_tag(canvas: np.ndarray, tag: PlacedTag, corners: np.ndarray) -> None:
    """Paint the plate of ``tag`` onto ``canvas`` (float32) with its corners at ``corners``."""
    import cv2

    tex = tag_image(tag.id, px_per_bit=16, margin_bits=MARGIN_BITS).astype(np.float32)
    n = tex.shape[0]
    H_, W_ = canvas.shape
    x0, y0 = np.maximum(np.floor(corners.min(axis=0)).astype(int) - 2, 0)
    x1, y1 = np.minimum(np.ceil(corners.max(axis=0)).astype(int) + 2, [W_, H_])
    if x1 <= x0 or y1 <= y0:
        return
    src = np.array([[-0.5, -0.5], [n - 0.5, -0.5], [n - 0.5, n - 0.5], [-0.5, n - 0.5]])
    H = cv2.getPerspectiveTransform(src.astype(np.float32), (corners - [x0, y0]).astype(np.float32))
    size = (int(x1 - x0), int(y1 - y0))
    warped = cv2.warpPerspective(tex, H, size, flags=cv2.INTER_LINEAR, borderValue=0)
    mask = cv2.warpPerspective(np.ones_like(tex), H, size, flags=cv2.INTER_LINEAR, borderValue=0)
    roi = canvas[y0:y1, x0:x1]
    roi[:] = roi * (1 - mask) + warped * mask


def occlude(image: np.ndarray, tag: PlacedTag, camera: Camera, value: int = 110) -> np.ndarray:
    """Copy of ``image`` with the plate of ``tag`` painted over (an occluding object)."""
    import cv2

    assert camera.R_world_camera is not None and camera.t_world_camera_m is not None
    half = tag.size_m * (8 + 2 * MARGIN_BITS) / 8 / 2 * 1.1
    plate = np.array([[-half, half, 0], [half, half, 0], [half, -half, 0], [-half, -half, 0]])
    world = plate @ tag.R.T + tag.t_m
    R_cw = camera.R_world_camera.T
    rvec = cv2.Rodrigues(R_cw)[0]
    tvec = -R_cw @ camera.t_world_camera_m
    pts, _ = cv2.projectPoints(world, rvec, tvec, camera.K, camera.dist)
    out = image.copy()
    cv2.fillConvexPoly(out, np.rint(pts.reshape(-1, 2)).astype(np.int32), int(value))
    return out


def rig_cameras(distance_m: float = 0.5, angle_deg: float = 25.0) -> tuple[Camera, Camera]:
    """Two 1280x720 cameras at ``distance_m`` from the rig, ``+-angle_deg`` to either side."""
    a = math.radians(angle_deg)
    target = (0.0, 0.03, 0.0)
    eye1 = (distance_m * math.sin(a), 0.03 + 0.1 * distance_m, distance_m * math.cos(a))
    eye2 = (-distance_m * math.sin(a), 0.03 - 0.1 * distance_m, distance_m * math.cos(a))
    return (look_at_camera(eye1, target, name="cam1"), look_at_camera(eye2, target, name="cam2"))


def random_pose_deg(hand: Hand, rng: np.random.Generator) -> np.ndarray:
    """(F, J) joint angles drawn uniformly inside each joint's limits, radians."""
    lo = np.asarray(hand.lower_rad())
    hi = np.asarray(hand.upper_rad())
    return lo + (hi - lo) * rng.random(lo.shape)


def accuracy_study(
    n_poses: int = 40,
    seed: int = 0,
    tag_size_m: float = 0.016,
    noise_std: float = 2.0,
    distance_m: float = 0.5,
) -> dict[str, float]:
    """Joint-angle errors (deg) over random poses: camera 1 alone, camera 2 alone, fused.

    Tags are stuck on at random offsets (+-40 deg); offsets are calibrated from one rendered
    known pose (all zero), then ``n_poses`` random poses inside the joint limits are rendered
    through both rig cameras (1280x720, f = 1000 px, ``distance_m`` away, +-25 deg to the side,
    image noise ``noise_std`` grey levels) and labelled.
    Returns RMS and max absolute error per variant, the fraction of joints observed, and
    ``tags_not_calibrated``: tags never found in the calibration frames (left out, so their
    joints count as unobserved). Raises ValueError when not even the palm tag is found.
    """
    from gripstate.groundtruth.angles import calibrate_offsets, fused_joint_angles
    from gripstate.groundtruth.apriltag import default_layout, make_detector, observe_tags
    from gripstate.hand import ROBOTIQ_3F

    hand = ROBOTIQ_3F
    rng = np.random.default_rng(seed)
    layout = default_layout(hand, tag_size_m)
    true_off = {t.id: float(rng.uniform(-40, 40)) for t in layout.tags}
    cams = rig_cameras(distance_m)
    det = make_detector()

    def observe(q: np.ndarray) -> list[dict[int, TagObservation]]:
        tags = finger_rig_poses(hand, q, layout, true_off)
        return [
            observe_tags(render_tags(tags, c, rng, noise_std=noise_std), c, layout, det)
            for c in cams
        ]

    zero = np.zeros((hand.n_fingers, hand.n_joints))
    # Calibrate from a few noisy frames; far away a tag can be missed in one. A tag never seen
    # at the known pose is left out of the layout: its joints count as unobserved.
    calib = [observe(zero)]
    seen = {i for cam in calib[0] for i in cam}
    while len(calib) < CALIBRATION_FRAMES and seen != {t.id for t in layout.tags}:
        calib.append(observe(zero))
        seen |= {i for cam in calib[-1] for i in cam}
    missing = sorted(t.id for t in layout.tags if t.id not in seen)
    if missing:
        layout = replace(layout, tags=tuple(t for t in layout.tags if t.id in seen))
        if not any(t.link == PALM for t in layout.tags):
            raise ValueError(
                f"accuracy_study: the palm tag was not found at {distance_m} m in "
                f"{CALIBRATION_FRAMES} frames; nothing can be measured (try larger tags)"
            )
    layout = calibrate_offsets(layout, calib, list(cams), zero)
    errs: dict[str, list[np.ndarray]] = {"cam1": [], "cam2": [], "fused": []}
    for _ in range(n_poses):
        q = random_pose_deg(hand, rng)
        obs = observe(q)
        for name, o, c in (
            ("cam1", [obs[0]], [cams[0]]),
            ("cam2", [obs[1]], [cams[1]]),
            ("fused", obs, list(cams)),
        ):
            errs[name].append(np.degrees(fused_joint_angles(o, c, layout) - q))
    out: dict[str, float] = {}
    for name, e in errs.items():
        a = np.abs(np.stack(e))
        out[f"{name}_rms_deg"] = float(np.sqrt(np.nanmean(a**2)))
        out[f"{name}_max_deg"] = float(np.nanmax(a))
        out[f"{name}_observed"] = float(np.isfinite(a).mean())
    out["tags_not_calibrated"] = float(len(missing))
    return out


# the settings of the study in docs/groundtruth.md: the default rig, then one change each
STUDY_SETTINGS: tuple[dict[str, float], ...] = (
    {},
    {"tag_size_m": 0.010},
    {"noise_std": 6.0},
    {"distance_m": 0.8},
)


def main(argv: list[str] | None = None) -> None:  # pragma: no cover - manual study
    """Print the accuracy study as JSON lines; ``--json PATH`` also writes it to one file
    (with the command and versions) that ``docs/update_numbers.py`` renders the docs table of
    (``docs/results/groundtruth_synthetic.json``)."""
    import argparse
    import json
    import shlex
    import sys
    import time
    from pathlib import Path

    from gripstate.provenance import versions

    ap = argparse.ArgumentParser(
        prog="python -m gripstate.groundtruth.synthetic", description="the accuracy study"
    )
    ap.add_argument("--json", type=Path, default=None, help="write the study to this file")
    args = ap.parse_args(argv)
    studies = []
    for kw in STUDY_SETTINGS:
        t0 = time.perf_counter()
        res = accuracy_study(**kw)  # type: ignore[arg-type]
        row = {"settings": kw, **res, "seconds": round(time.perf_counter() - t0, 1)}
        print(json.dumps({**row, **{k: round(v, 4) for k, v in res.items()}}), flush=True)
        studies.append(row)  # unrounded: the docs round once
    if args.json is not None:
        import inspect

        sig = inspect.signature(accuracy_study).parameters
        doc = {
            "command": shlex.join(
                ["python", "-m", "gripstate.groundtruth.synthetic", *(argv or sys.argv[1:])]
            ),
            "defaults": {k: v.default for k, v in sig.items()},
            "versions": versions(("gripstate", "numpy", "opencv-python-headless")),
            "studies": studies,
        }
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(json.dumps(doc, indent=1) + "\n", encoding="utf-8")
        print(f"wrote {args.json}")


if __name__ == "__main__":  # pragma: no cover - manual study
    main()
