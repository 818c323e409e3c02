<mujoco model="scene">
  <include file="robotiq_3f.xml" />
  <worldbody>
    <light name="top" pos="0.1 0 1.0" dir="0 0 -1" directional="true" />
    <geom name="table" type="plane" size="0.5 0.5 0.01" material="table" contype="4" conaffinity="1" priority="2" condim="3" friction="0.5 0.005 0.0001" solref="0.004 1" />
    <camera name="side" pos="0.10 -0.42 0.30" xyaxes="1 0 0 0 0.55 0.83" fovy="45" />
    <camera name="top" pos="0.09 0 0.45" xyaxes="0 -1 0 1 0 0" fovy="45" />
  </worldbody>
  <asset>
    <texture name="grid" type="2d" builtin="checker" width="256" height="256" rgb1="0.55 0.5 0.45" rgb2="0.5 0.45 0.4" />
    <material name="table" texture="grid" texrepeat="8 8" />
  </asset>
</mujoco>
