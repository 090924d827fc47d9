<!--
  exosim lower-limb humanoid (template).

  Numbers are those of de Leva's (1996) reference male: stature 1.741 m, mass 73 kg.
  `exosim.model.build(subject)` rescales every body position, inertial, geom and site from the
  subject's height, mass and sex (exosim/anthropometry.py); names never change.

  Frames: x forward, y left, z up. All joint angles are 0 in upright standing.
  Positive directions: hip flexion, adduction, internal rotation; knee flexion; ankle dorsiflexion;
  subtalar inversion; lumbar extension, bending to the left, rotation to the left.
  The subtalar axis is simplified to the foot's long axis through the ankle joint centre.
  The arms are lumped into the torso (no arm swing). Units: m, kg, rad.
-->
<mujoco model="exosim_humanoid">
  <compiler angle="radian" autolimits="true"/>
  <option timestep="0.002" integrator="implicitfast"/>

  <default>
    <default class="humanoid">
      <joint type="hinge" damping="0" armature="0"/>
      <geom contype="0" conaffinity="0" group="2" density="0" rgba="0.8 0.6 0.45 1"/>
      <site group="4" size="0.01" rgba="1 0 0 1"/>
      <!-- Physiological ranges of motion, rad. -->
      <default class="lumbar">
        <joint range="-0.52 0.52"/>                <!-- ±30° -->
      </default>
      <default class="hip_flexion">
        <joint range="-0.52 2.09"/>                <!-- -30° .. 120° -->
      </default>
      <default class="hip_adduction">
        <joint range="-0.79 0.52"/>                <!-- -45° .. 30° -->
      </default>
      <default class="hip_rotation">
        <joint range="-0.79 0.79"/>                <!-- ±45° -->
      </default>
      <default class="knee">
        <joint range="-0.09 2.44" axis="0 1 0"/>   <!-- -5° .. 140° -->
      </default>
      <default class="ankle">
        <joint range="-0.87 0.52" axis="0 -1 0"/>  <!-- -50° (plantar) .. 30° (dorsi) -->
      </default>
      <default class="subtalar">
        <joint range="-0.35 0.35"/>                <!-- ±20° inversion / eversion -->
      </default>
      <default class="foot_contact">
        <!-- Only the feet touch the belt: contype 1 meets the belt's conaffinity 1. The foot is
             rigid (no toe joint), so it rolls off on the metatarsal heads, as a real foot does
             with its toes bent; the toes themselves carry no contact sphere. -->
        <geom type="sphere" contype="1" conaffinity="0" condim="3" friction="1.0 0.005 0.0001"
              solref="0.01 1" group="3" rgba="0.2 0.2 0.2 1"/>
      </default>
    </default>
  </default>

  <worldbody>
    <body name="pelvis" childclass="humanoid" pos="0 0 0.924">
      <freejoint name="root"/>
      <inertial pos="0 0 0.057" mass="8.154" diaginertia="0.0655 0.0526 0.0596"/>
      <geom name="pelvis" type="capsule" fromto="0 -0.085 0.03 0 0.085 0.03" size="0.07"/>
      <site name="pelvis_origin"/>
      <site name="exo_belt_mount" pos="-0.11 0 0.06"/>

      <body name="torso" pos="0 0 0.146">
        <joint name="lumbar_extension" class="lumbar" axis="0 -1 0"/>
        <joint name="lumbar_bending" class="lumbar" axis="-1 0 0"/>
        <joint name="lumbar_rotation" class="lumbar" axis="0 0 1"/>
        <inertial pos="0 0 0.237" mass="35.85" diaginertia="1.800 1.427 0.519"/>
        <geom name="torso" type="capsule" fromto="0 0 0.05 0 0 0.34" size="0.12"/>
        <geom name="head" type="sphere" pos="0 0 0.716" size="0.1"/>
        <geom name="arm_l" type="capsule" fromto="0 0.174 0.351 0 0.174 -0.286" size="0.04"/>
        <geom name="arm_r" type="capsule" fromto="0 -0.174 0.351 0 -0.174 -0.286" size="0.04"/>
        <site name="vertex" pos="0 0 0.817"/>
      </body>

      <body name="thigh_l" pos="0 0.0853 0">
        <joint name="hip_flexion_l" class="hip_flexion" axis="0 -1 0"/>
        <joint name="hip_adduction_l" class="hip_adduction" axis="-1 0 0"/>
        <joint name="hip_rotation_l" class="hip_rotation" axis="0 0 -1"/>
        <inertial pos="0 0 -0.173" mass="10.337" diaginertia="0.1994 0.1994 0.0409"/>
        <geom name="thigh_l" type="capsule" fromto="0 0 0 0 0 -0.422" size="0.06"/>
        <site name="hip_l"/>
        <site name="exo_thigh_mount_l" pos="0 0.07 -0.17"/>
        <body name="shank_l" pos="0 0 -0.422">
          <joint name="knee_flexion_l" class="knee"/>
          <inertial pos="0 0 -0.191" mass="3.161" diaginertia="0.0375 0.0360 0.0062"/>
          <geom name="shank_l" type="capsule" fromto="0 0 0 0 0 -0.434" size="0.045"/>
          <site name="knee_l"/>
          <body name="foot_l" pos="0 0 -0.434">
            <joint name="ankle_dorsiflexion_l" class="ankle"/>
            <joint name="subtalar_inversion_l" class="subtalar" axis="-1 0 0"/>
            <inertial pos="0.062 0 -0.041" mass="1.0" diaginertia="0.0010 0.0040 0.0044"/>
            <geom name="foot_l" type="box" pos="0.078 0 -0.045" size="0.129 0.048 0.022"/>
            <geom name="heel_l" class="foot_contact" pos="-0.031 0 -0.047" size="0.021"/>
            <geom name="mtp_medial_l" class="foot_contact" pos="0.137 -0.038 -0.054" size="0.014"/>
            <geom name="mtp_lateral_l" class="foot_contact" pos="0.137 0.038 -0.054" size="0.014"/>
            <site name="ankle_l"/>
            <site name="sole_heel_l" pos="-0.052 0 -0.068"/>
            <site name="sole_toe_l" pos="0.206 0 -0.068"/>
          </body>
        </body>
      </body>

      <body name="thigh_r" pos="0 -0.0853 0">
        <joint name="hip_flexion_r" class="hip_flexion" axis="0 -1 0"/>
        <joint name="hip_adduction_r" class="hip_adduction" axis="1 0 0"/>
        <joint name="hip_rotation_r" class="hip_rotation" axis="0 0 1"/>
        <inertial pos="0 0 -0.173" mass="10.337" diaginertia="0.1994 0.1994 0.0409"/>
        <geom name="thigh_r" type="capsule" fromto="0 0 0 0 0 -0.422" size="0.06"/>
        <site name="hip_r"/>
        <site name="exo_thigh_mount_r" pos="0 -0.07 -0.17"/>
        <body name="shank_r" pos="0 0 -0.422">
          <joint name="knee_flexion_r" class="knee"/>
          <inertial pos="0 0 -0.191" mass="3.161" diaginertia="0.0375 0.0360 0.0062"/>
          <geom name="shank_r" type="capsule" fromto="0 0 0 0 0 -0.434" size="0.045"/>
          <site name="knee_r"/>
          <body name="foot_r" pos="0 0 -0.434">
            <joint name="ankle_dorsiflexion_r" class="ankle"/>
            <joint name="subtalar_inversion_r" class="subtalar" axis="1 0 0"/>
            <inertial pos="0.062 0 -0.041" mass="1.0" diaginertia="0.0010 0.0040 0.0044"/>
            <geom name="foot_r" type="box" pos="0.078 0 -0.045" size="0.129 0.048 0.022"/>
            <geom name="heel_r" class="foot_contact" pos="-0.031 0 -0.047" size="0.021"/>
            <geom name="mtp_medial_r" class="foot_contact" pos="0.137 0.038 -0.054" size="0.014"/>
            <geom name="mtp_lateral_r" class="foot_contact" pos="0.137 -0.038 -0.054" size="0.014"/>
            <site name="ankle_r"/>
            <site name="sole_heel_r" pos="-0.052 0 -0.068"/>
            <site name="sole_toe_r" pos="0.206 0 -0.068"/>
          </body>
        </body>
      </body>
    </body>
  </worldbody>
</mujoco>
