<!--
  Portable hip exoskeleton (template): a belt with a back frame carrying two motor housings on the
  hip flexion axes, and a thigh link ending in a cuff, used once per side.
  `exosim.model.build` attaches `belt` to the pelvis site `exo_belt_mount` (prefix "exo_") and
  `thigh_link` to the thigh sites `exo_thigh_mount_{l,r}` (suffixes "_l", "_r"; the right one is
  mirrored), moves the motor housings onto the subject's hip axes, sets every mass from `ExoSpec`,
  and adds the motors and encoders on the person's hip flexion joints: in this version the exo's
  axes are aligned with them. Geoms carry their attributes inline: MuJoCo copies a child's default
  classes at every attach. Numbers are ExoSpec's defaults for a 1.74 m person; units m, kg.
-->
<mujoco model="exosim_hip_exo">
  <compiler angle="radian" autolimits="true"/>

  <worldbody>
    <body name="belt">
      <inertial pos="0.02 0 -0.02" mass="1.2" diaginertia="0.012 0.006 0.012"/>
      <geom name="back_frame" type="box" size="0.03 0.12 0.08"
            contype="0" conaffinity="0" group="2" rgba="0.15 0.35 0.75 1"/>
      <geom name="belt_strap" type="box" pos="0.11 0 -0.02" size="0.11 0.16 0.02"
            contype="0" conaffinity="0" group="2" rgba="0.1 0.1 0.1 1"/>
      <!-- Motor housings (stator side); build() moves them onto the hip flexion axes. -->
      <body name="motor_l" pos="0.11 0.155 -0.06">
        <inertial pos="0 0 0" mass="0.6" diaginertia="0.0006 0.0008 0.0006"/>
        <geom name="motor_l" type="cylinder" size="0.045 0.025" zaxis="0 1 0"
              contype="0" conaffinity="0" group="2" rgba="0.15 0.35 0.75 1"/>
      </body>
      <body name="motor_r" pos="0.11 -0.155 -0.06">
        <inertial pos="0 0 0" mass="0.6" diaginertia="0.0006 0.0008 0.0006"/>
        <geom name="motor_r" type="cylinder" size="0.045 0.025" zaxis="0 1 0"
              contype="0" conaffinity="0" group="2" rgba="0.15 0.35 0.75 1"/>
      </body>
    </body>
    <!-- Left-side geometry (y > 0 lateral); build() mirrors it for the right thigh. -->
    <body name="thigh_link">
      <inertial pos="0 0 0.02" mass="0.4" diaginertia="0.0015 0.0015 0.0002"/>
      <geom name="thigh_link" type="box" pos="0 0 0.08" size="0.012 0.006 0.09"
            contype="0" conaffinity="0" group="2" rgba="0.15 0.35 0.75 1"/>
      <geom name="cuff" type="box" pos="0.03 -0.02 -0.02" size="0.01 0.04 0.04"
            contype="0" conaffinity="0" group="2" rgba="0.1 0.1 0.1 1"/>
    </body>
  </worldbody>
</mujoco>
