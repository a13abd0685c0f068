<!--
  Custom-Ant: the source robot of the AIRL / ML-IRL transfer experiments, on current MuJoCo.
  Compared with Gymnasium's ant.xml: gear 30 on every motor (it flips less often), default
  friction 1.5, and four "eye" and two "eyebrow" capsules on the torso (they add mass; the eyes
  face -y). Disabled-Ant (disabled_ant.xml) is derived from this file by `python -m envs.build_models`.
  Actuator order: hip_4, ankle_4, hip_1, ankle_1, hip_2, ankle_2, hip_3, ankle_3 (as Gymnasium).
-->
<mujoco model="custom_ant">
  <compiler angle="degree" inertiafromgeom="true"/>
  <option integrator="RK4" timestep="0.01"/>
  <default>
    <joint armature="1" damping="1" limited="true"/>
    <geom conaffinity="0" condim="3" density="5.0" friction="1.5 0.5 0.5" margin="0.01" rgba="0.8 0.6 0.4 1"/>
  </default>
  <asset>
    <texture name="skybox" builtin="gradient" height="100" rgb1="1 1 1" rgb2="0 0 0" type="skybox" width="100"/>
    <texture builtin="checker" height="100" name="texplane" rgb1="0 0 0" rgb2="0.8 0.8 0.8" type="2d" width="100"/>
    <material name="MatPlane" reflectance="0.5" shininess="1" specular="1" texrepeat="60 60" texture="texplane"/>
  </asset>
  <worldbody>
    <light name="sun" cutoff="100" diffuse="0.8 0.8 0.8" dir="0 0 -1.3" directional="true" exponent="1" pos="0 0 1.3" specular="0.1 0.1 0.1"/>
    <geom conaffinity="1" condim="3" material="MatPlane" name="floor" pos="0 0 0" rgba="0.8 0.9 0.8 1" size="40 40 40" type="plane"/>
    <body name="torso" pos="0 0 0.75">
      <camera name="track" mode="trackcom" pos="0 -3 0.3" xyaxes="1 0 0 0 0 1"/>
      <geom name="torso_geom" pos="0 0 0" size="0.25" type="sphere"/>
      <joint armature="0" damping="0" limited="false" margin="0.01" name="root" pos="0 0 0" type="free"/>
      <geom fromto="0.07 0 0.1 0.07 -0.21 0.1" name="eye_1" rgba="1 1 1 1" size="0.03" type="capsule"/>
      <geom fromto="0.07 0 0.1 0.07 -0.23 0.1" name="pupil_1" rgba="0 0 0 1" size="0.02" type="capsule"/>
      <geom fromto="-0.07 0 0.1 -0.07 -0.21 0.1" name="eye_2" rgba="1 1 1 1" size="0.03" type="capsule"/>
      <geom fromto="-0.07 0 0.1 -0.07 -0.23 0.1" name="pupil_2" rgba="0 0 0 1" size="0.02" type="capsule"/>
      <geom fromto="0.04 -0.21 0.17 0.1 -0.21 0.2" name="brow_1" rgba="0 0 0 1" size="0.02" type="capsule"/>
      <geom fromto="-0.04 -0.21 0.17 -0.1 -0.21 0.2" name="brow_2" rgba="0 0 0 1" size="0.02" type="capsule"/>
      <body name="front_left_leg" pos="0 0 0">
        <geom fromto="0 0 0 0.2 0.2 0" name="aux_1_geom" size="0.08" type="capsule"/>
        <body name="aux_1" pos="0.2 0.2 0">
          <joint axis="0 0 1" name="hip_1" pos="0 0 0" range="-30 30" type="hinge"/>
          <geom fromto="0 0 0 0.2 0.2 0" name="thigh_1_geom" size="0.08" type="capsule"/>
          <body name="shin_1" pos="0.2 0.2 0">
            <joint axis="-1 1 0" name="ankle_1" pos="0 0 0" range="30 70" type="hinge"/>
            <geom fromto="0 0 0 0.4 0.4 0" name="shin_1_geom" size="0.08" type="capsule"/>
          </body>
        </body>
      </body>
      <body name="front_right_leg" pos="0 0 0">
        <geom fromto="0 0 0 -0.2 0.2 0" name="aux_2_geom" size="0.08" type="capsule"/>
        <body name="aux_2" pos="-0.2 0.2 0">
          <joint axis="0 0 1" name="hip_2" pos="0 0 0" range="-30 30" type="hinge"/>
          <geom fromto="0 0 0 -0.2 0.2 0" name="thigh_2_geom" size="0.08" type="capsule"/>
          <body name="shin_2" pos="-0.2 0.2 0">
            <joint axis="1 1 0" name="ankle_2" pos="0 0 0" range="-70 -30" type="hinge"/>
            <geom fromto="0 0 0 -0.4 0.4 0" name="shin_2_geom" size="0.08" type="capsule"/>
          </body>
        </body>
      </body>
      <body name="back_left_leg" pos="0 0 0">
        <geom fromto="0 0 0 -0.2 -0.2 0" name="aux_3_geom" size="0.08" type="capsule"/>
        <body name="aux_3" pos="-0.2 -0.2 0">
          <joint axis="0 0 1" name="hip_3" pos="0 0 0" range="-30 30" type="hinge"/>
          <geom fromto="0 0 0 -0.2 -0.2 0" name="thigh_3_geom" size="0.08" type="capsule"/>
          <body name="shin_3" pos="-0.2 -0.2 0">
            <joint axis="-1 1 0" name="ankle_3" pos="0 0 0" range="-70 -30" type="hinge"/>
            <geom fromto="0 0 0 -0.4 -0.4 0" name="shin_3_geom" size="0.08" type="capsule"/>
          </body>
        </body>
      </body>
      <body name="back_right_leg" pos="0 0 0">
        <geom fromto="0 0 0 0.2 -0.2 0" name="aux_4_geom" size="0.08" type="capsule"/>
        <body name="aux_4" pos="0.2 -0.2 0">
          <joint axis="0 0 1" name="hip_4" pos="0 0 0" range="-30 30" type="hinge"/>
          <geom fromto="0 0 0 0.2 -0.2 0" name="thigh_4_geom" size="0.08" type="capsule"/>
          <body name="shin_4" pos="0.2 -0.2 0">
            <joint axis="1 1 0" name="ankle_4" pos="0 0 0" range="30 70" type="hinge"/>
            <geom fromto="0 0 0 0.4 -0.4 0" name="shin_4_geom" size="0.08" type="capsule"/>
          </body>
        </body>
      </body>
    </body>
  </worldbody>
  <actuator>
    <motor ctrllimited="true" ctrlrange="-1 1" gear="30" joint="hip_4" name="hip_4"/>
    <motor ctrllimited="true" ctrlrange="-1 1" gear="30" joint="ankle_4" name="ankle_4"/>
    <motor ctrllimited="true" ctrlrange="-1 1" gear="30" joint="hip_1" name="hip_1"/>
    <motor ctrllimited="true" ctrlrange="-1 1" gear="30" joint="ankle_1" name="ankle_1"/>
    <motor ctrllimited="true" ctrlrange="-1 1" gear="30" joint="hip_2" name="hip_2"/>
    <motor ctrllimited="true" ctrlrange="-1 1" gear="30" joint="ankle_2" name="ankle_2"/>
    <motor ctrllimited="true" ctrlrange="-1 1" gear="30" joint="hip_3" name="hip_3"/>
    <motor ctrllimited="true" ctrlrange="-1 1" gear="30" joint="ankle_3" name="ankle_3"/>
  </actuator>
</mujoco>
