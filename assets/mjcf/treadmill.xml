<!--
  Treadmill scene for the exosim humanoid. The belt is a long box on a slide joint along x whose
  velocity actuator (`belt`, ctrl in m/s; negative = belt moving backward under the person) drives
  it; the person walks in place on it. Units: m, kg, s.
-->
<mujoco model="exosim_treadmill">
  <include file="humanoid.xml"/>

  <statistic center="0 0 0.9" extent="2.0"/>

  <visual>
    <headlight diffuse="0.6 0.6 0.6" ambient="0.3 0.3 0.3" specular="0 0 0"/>
    <global azimuth="120" elevation="-15"/>
  </visual>

  <asset>
    <texture name="belt" type="2d" builtin="checker" rgb1="0.15 0.15 0.15" rgb2="0.25 0.25 0.25"
             width="300" height="300"/>
    <material name="belt" texture="belt" texrepeat="2 1" texuniform="true"/>
  </asset>

  <worldbody>
    <light pos="0 0 3" dir="0 0 -1" directional="true"/>
    <geom name="treadmill_frame" type="box" pos="0 0 -0.06" size="1.2 0.45 0.04"
          contype="0" conaffinity="0" rgba="0.4 0.4 0.45 1"/>
    <body name="treadmill_belt">
      <joint name="belt" type="slide" axis="1 0 0" damping="0"/>
      <!-- Heavy, so the feet barely perturb the commanded belt speed. -->
      <inertial pos="0 0 -0.01" mass="1000" diaginertia="1 1 1"/>
      <!-- 2 km long: longer than any protocol's belt travel, so the feet never run off it. -->
      <geom name="belt" type="box" pos="0 0 -0.01" size="2000 0.4 0.01" material="belt"
            contype="0" conaffinity="1" condim="3" friction="1.0 0.005 0.0001"/>
    </body>
  </worldbody>

  <actuator>
    <velocity name="belt" joint="belt" kv="100000" ctrlrange="-3 3"/>
  </actuator>
</mujoco>
