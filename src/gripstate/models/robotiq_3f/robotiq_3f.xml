<mujoco model="robotiq_3f">
  <compiler angle="radian" autolimits="true" />
  <option timestep="0.002" integrator="implicitfast" iterations="50" cone="pyramidal" />
  <size memory="4M" />
  <default>
    <default class="finger">
      <geom contype="2" conaffinity="1" condim="3" friction="1 0.005 0.0001" solref="0.004 1" rgba="0.25 0.25 0.28 1" />
    </default>
  </default>
  <worldbody>
    <body name="palm" pos="0 0 0.075" xyaxes="0 1 0 0 0 1">
      <geom name="palm_geom" type="box" pos="0 0 0.012" size="0.068 0.058 0.018" contype="4" conaffinity="1" solref="0.004 1" rgba="0.35 0.35 0.38 1" />
      <body name="A_base" pos="-0.04 0 0.039" xyaxes="1 0 0 0 1 0">
        <geom name="A_knuckle" type="cylinder" size="0.012 0.014" xyaxes="1 0 0 0 0 1" contype="0" conaffinity="0" group="1" rgba="0.2 0.2 0.22 1" mass="0" />
        <body name="A_phalanx1" pos="0 0 0" euler="0 -0.349066 0">
          <joint name="A_joint1" type="hinge" axis="0 1 0" range="0 1.22173" stiffness="0.06" springref="-15" damping="0.015" frictionloss="0.18" armature="0.003" />
          <geom name="A_link1" type="capsule" fromto="0 0 0 0 0 0.05715" size="0.009" mass="0.05" class="finger" />
          <geom name="A_pad1" type="box" pos="0.01 0 0.028575" size="0.002 0.011 0.021717" mass="0.002" rgba="0.9 0.55 0.1 1" class="finger" />
          <site name="A_touch1" type="box" pos="0.011 0 0.028575" size="0.007 0.015 0.025717" group="3" rgba="0 0.6 1 0.2" />
          <body name="A_phalanx2" pos="0 0 0.05715" euler="0 0 0">
            <joint name="A_joint2" type="hinge" axis="0 1 0" range="0 1.5708" stiffness="0.06" springref="-20" damping="0.015" frictionloss="0" armature="0.003" />
            <geom name="A_link2" type="capsule" fromto="0 0 0 0 0 0.039" size="0.009" mass="0.03" class="finger" />
            <geom name="A_pad2" type="box" pos="0.01 0 0.0195" size="0.002 0.011 0.01482" mass="0.002" rgba="0.9 0.55 0.1 1" class="finger" />
            <site name="A_touch2" type="box" pos="0.011 0 0.0195" size="0.007 0.015 0.01882" group="3" rgba="0 0.6 1 0.2" />
            <body name="A_phalanx3" pos="0 0 0.039" euler="0 0.349066 0">
              <joint name="A_joint3" type="hinge" axis="0 1 0" range="-0.959931 0.750492" stiffness="0.06" springref="-14" damping="0.015" frictionloss="0" armature="0.003" />
              <geom name="A_link3" type="capsule" fromto="0 0 0 0 0 0.038" size="0.009" mass="0.02" class="finger" />
              <geom name="A_pad3" type="box" pos="0.01 0 0.019" size="0.002 0.011 0.01444" mass="0.002" rgba="0.9 0.55 0.1 1" class="finger" />
              <site name="A_touch3" type="box" pos="0.011 0 0.019" size="0.007 0.015 0.01844" group="3" rgba="0 0.6 1 0.2" />
            </body>
          </body>
        </body>
      </body>
      <body name="B_base" pos="0.043 0.037 0.038" xyaxes="-1 0 0 0 -1 0">
        <geom name="B_knuckle" type="cylinder" size="0.012 0.014" xyaxes="1 0 0 0 0 1" contype="0" conaffinity="0" group="1" rgba="0.2 0.2 0.22 1" mass="0" />
        <body name="B_phalanx1" pos="0 0 0" euler="0 -0.349066 0">
          <joint name="B_joint1" type="hinge" axis="0 1 0" range="0 1.22173" stiffness="0.06" springref="-15" damping="0.015" frictionloss="0.18" armature="0.003" />
          <geom name="B_link1" type="capsule" fromto="0 0 0 0 0 0.05715" size="0.009" mass="0.05" class="finger" />
          <geom name="B_pad1" type="box" pos="0.01 0 0.028575" size="0.002 0.011 0.021717" mass="0.002" rgba="0.9 0.55 0.1 1" class="finger" />
          <site name="B_touch1" type="box" pos="0.011 0 0.028575" size="0.007 0.015 0.025717" group="3" rgba="0 0.6 1 0.2" />
          <body name="B_phalanx2" pos="0 0 0.05715" euler="0 0 0">
            <joint name="B_joint2" type="hinge" axis="0 1 0" range="0 1.5708" stiffness="0.06" springref="-20" damping="0.015" frictionloss="0" armature="0.003" />
            <geom name="B_link2" type="capsule" fromto="0 0 0 0 0 0.039" size="0.009" mass="0.03" class="finger" />
            <geom name="B_pad2" type="box" pos="0.01 0 0.0195" size="0.002 0.011 0.01482" mass="0.002" rgba="0.9 0.55 0.1 1" class="finger" />
            <site name="B_touch2" type="box" pos="0.011 0 0.0195" size="0.007 0.015 0.01882" group="3" rgba="0 0.6 1 0.2" />
            <body name="B_phalanx3" pos="0 0 0.039" euler="0 0.349066 0">
              <joint name="B_joint3" type="hinge" axis="0 1 0" range="-0.959931 0.750492" stiffness="0.06" springref="-14" damping="0.015" frictionloss="0" armature="0.003" />
              <geom name="B_link3" type="capsule" fromto="0 0 0 0 0 0.038" size="0.009" mass="0.02" class="finger" />
              <geom name="B_pad3" type="box" pos="0.01 0 0.019" size="0.002 0.011 0.01444" mass="0.002" rgba="0.9 0.55 0.1 1" class="finger" />
              <site name="B_touch3" type="box" pos="0.011 0 0.019" size="0.007 0.015 0.01844" group="3" rgba="0 0.6 1 0.2" />
            </body>
          </body>
        </body>
      </body>
      <body name="C_base" pos="0.043 -0.037 0.038" xyaxes="-1 0 0 0 -1 0">
        <geom name="C_knuckle" type="cylinder" size="0.012 0.014" xyaxes="1 0 0 0 0 1" contype="0" conaffinity="0" group="1" rgba="0.2 0.2 0.22 1" mass="0" />
        <body name="C_phalanx1" pos="0 0 0" euler="0 -0.349066 0">
          <joint name="C_joint1" type="hinge" axis="0 1 0" range="0 1.22173" stiffness="0.06" springref="-15" damping="0.015" frictionloss="0.18" armature="0.003" />
          <geom name="C_link1" type="capsule" fromto="0 0 0 0 0 0.05715" size="0.009" mass="0.05" class="finger" />
          <geom name="C_pad1" type="box" pos="0.01 0 0.028575" size="0.002 0.011 0.021717" mass="0.002" rgba="0.9 0.55 0.1 1" class="finger" />
          <site name="C_touch1" type="box" pos="0.011 0 0.028575" size="0.007 0.015 0.025717" group="3" rgba="0 0.6 1 0.2" />
          <body name="C_phalanx2" pos="0 0 0.05715" euler="0 0 0">
            <joint name="C_joint2" type="hinge" axis="0 1 0" range="0 1.5708" stiffness="0.06" springref="-20" damping="0.015" frictionloss="0" armature="0.003" />
            <geom name="C_link2" type="capsule" fromto="0 0 0 0 0 0.039" size="0.009" mass="0.03" class="finger" />
            <geom name="C_pad2" type="box" pos="0.01 0 0.0195" size="0.002 0.011 0.01482" mass="0.002" rgba="0.9 0.55 0.1 1" class="finger" />
            <site name="C_touch2" type="box" pos="0.011 0 0.0195" size="0.007 0.015 0.01882" group="3" rgba="0 0.6 1 0.2" />
            <body name="C_phalanx3" pos="0 0 0.039" euler="0 0.349066 0">
              <joint name="C_joint3" type="hinge" axis="0 1 0" range="-0.959931 0.750492" stiffness="0.06" springref="-14" damping="0.015" frictionloss="0" armature="0.003" />
              <geom name="C_link3" type="capsule" fromto="0 0 0 0 0 0.038" size="0.009" mass="0.02" class="finger" />
              <geom name="C_pad3" type="box" pos="0.01 0 0.019" size="0.002 0.011 0.01444" mass="0.002" rgba="0.9 0.55 0.1 1" class="finger" />
              <site name="C_touch3" type="box" pos="0.011 0 0.019" size="0.007 0.015 0.01844" group="3" rgba="0 0.6 1 0.2" />
            </body>
          </body>
        </body>
      </body>
    </body>
  </worldbody>
  <tendon>
    <fixed name="A_orient" range="0 10" solreflimit="0.004 1">
      <joint joint="A_joint1" coef="1" />
      <joint joint="A_joint2" coef="1" />
      <joint joint="A_joint3" coef="1" />
    </fixed>
    <fixed name="A_drive">
      <joint joint="A_joint1" coef="1" />
      <joint joint="A_joint2" coef="0.711111" />
      <joint joint="A_joint3" coef="0.35" />
    </fixed>
    <fixed name="B_orient" range="0 10" solreflimit="0.004 1">
      <joint joint="B_joint1" coef="1" />
      <joint joint="B_joint2" coef="1" />
      <joint joint="B_joint3" coef="1" />
    </fixed>
    <fixed name="B_drive">
      <joint joint="B_joint1" coef="1" />
      <joint joint="B_joint2" coef="0.711111" />
      <joint joint="B_joint3" coef="0.35" />
    </fixed>
    <fixed name="C_orient" range="0 10" solreflimit="0.004 1">
      <joint joint="C_joint1" coef="1" />
      <joint joint="C_joint2" coef="1" />
      <joint joint="C_joint3" coef="1" />
    </fixed>
    <fixed name="C_drive">
      <joint joint="C_joint1" coef="1" />
      <joint joint="C_joint2" coef="0.711111" />
      <joint joint="C_joint3" coef="0.35" />
    </fixed>
  </tendon>
  <actuator>
    <position name="A_motor" tendon="A_drive" kp="1500" kv="1.5" forcerange="-15 15" />
    <position name="B_motor" tendon="B_drive" kp="1500" kv="1.5" forcerange="-15 15" />
    <position name="C_motor" tendon="C_drive" kp="1500" kv="1.5" forcerange="-15 15" />
  </actuator>
  <sensor>
    <touch name="A_touch1" site="A_touch1" />
    <touch name="A_touch2" site="A_touch2" />
    <touch name="A_touch3" site="A_touch3" />
    <touch name="B_touch1" site="B_touch1" />
    <touch name="B_touch2" site="B_touch2" />
    <touch name="B_touch3" site="B_touch3" />
    <touch name="C_touch1" site="C_touch1" />
    <touch name="C_touch2" site="C_touch2" />
    <touch name="C_touch3" site="C_touch3" />
  </sensor>
</mujoco>
