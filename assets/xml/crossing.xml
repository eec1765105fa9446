<!--
  pedmujoco crossing scene, crossing frame (docs/design.md "Frame"):
  origin = centre of the zebra crossing, x along the road, y across it, z up.
  The vehicle drives along y = 0 from +x towards -x; the pedestrian crosses towards +y.

  The numbers below are the defaults of pedmujoco.geometry.SiteGeometry and of
  pedmujoco.scene.AgentDims; pedmujoco.scene.build_scene() rewrites every dimension
  from those parameters through MjSpec, so a data set's site replaces them.

  Collisions: only the two agent bodies collide (contype/conaffinity 1<->2); the
  static scenery has contype = conaffinity = 0. Both agents are kinematic: each has a
  free joint whose qpos the environment writes, followed by mj_kinematics and
  mj_collision (mocap-mocap pairs are dropped by MuJoCo, docs/design.md "Contacts").
-->
<mujoco model="crossing">
  <compiler angle="radian" autolimits="true"/>
  <option timestep="0.1" gravity="0 0 0" integrator="Euler"/>
  <size memory="2M"/>
  <visual>
    <global offwidth="640" offheight="480"/>
    <headlight ambient="0.45 0.45 0.45" diffuse="0.5 0.5 0.5" specular="0 0 0"/>
    <quality shadowsize="0"/>
  </visual>

  <asset>
    <material name="mat_ground" rgba="0.35 0.5 0.3 1"/>
    <material name="mat_road" rgba="0.22 0.22 0.24 1"/>
    <material name="mat_paint" rgba="0.95 0.95 0.95 1"/>
    <material name="mat_kerb" rgba="0.6 0.6 0.6 1"/>
    <material name="mat_pavement" rgba="0.7 0.68 0.62 1"/>
    <material name="mat_pedestrian" rgba="0.95 0.75 0.1 1"/>
    <material name="mat_vehicle" rgba="0.15 0.35 0.85 1"/>
    <material name="mat_head" rgba="0.9 0.6 0.45 1"/>
  </asset>

  <default>
    <default class="scenery">
      <geom contype="0" conaffinity="0" group="0"/>
    </default>
  </default>

  <worldbody>
    <light name="sun" pos="0 0 50" dir="0 0 -1" directional="true" diffuse="0.6 0.6 0.6"/>
    <camera name="top_view" pos="0 0 40" xyaxes="1 0 0 0 1 0" fovy="45"/>
    <site name="crossing_point" pos="0 0 0.02" size="0.15" rgba="1 0 0 1" group="2"/>

    <geom name="ground" class="scenery" type="plane" size="60 60 0.1" pos="0 0 -0.02" material="mat_ground"/>
    <geom name="road" class="scenery" type="box" size="40 1.75 0.005" pos="0 0 -0.005" material="mat_road"/>
    <geom name="lane_edge_near" class="scenery" type="box" size="40 0.05 0.001" pos="0 -1.75 0.001" material="mat_paint"/>
    <geom name="lane_edge_far" class="scenery" type="box" size="40 0.05 0.001" pos="0 1.75 0.001" material="mat_paint"/>
    <geom name="kerb_near" class="scenery" type="box" size="40 0.1 0.075" pos="0 -1.85 0.075" material="mat_kerb"/>
    <geom name="kerb_far" class="scenery" type="box" size="40 0.1 0.075" pos="0 1.85 0.075" material="mat_kerb"/>
    <geom name="pavement_near" class="scenery" type="box" size="40 2 0.075" pos="0 -3.95 0.075" material="mat_pavement"/>
    <geom name="pavement_far" class="scenery" type="box" size="40 2 0.075" pos="0 3.95 0.075" material="mat_pavement"/>
    <geom name="zebra_stripe_0" class="scenery" type="box" size="1.5 0.25 0.002" pos="0 -1.25 0.002" material="mat_paint"/>
    <geom name="zebra_stripe_1" class="scenery" type="box" size="1.5 0.25 0.002" pos="0 -0.25 0.002" material="mat_paint"/>
    <geom name="zebra_stripe_2" class="scenery" type="box" size="1.5 0.25 0.002" pos="0 0.75 0.002" material="mat_paint"/>

    <!-- Pedestrian: capsule, radius 0.25 m, 1.7 m tall; yaw of the body = -heading. -->
    <body name="pedestrian" pos="0 -5 0">
      <freejoint name="pedestrian_root"/>
      <geom name="pedestrian_body" type="capsule" size="0.25 0.6" pos="0 0 0.85"
            contype="1" conaffinity="2" material="mat_pedestrian" mass="70"/>
      <site name="pedestrian_ground" pos="0 0 0.01" size="0.05" group="2"/>
      <!-- The head turns with the gaze, phi relative to the body (hinge angle = -phi). -->
      <body name="pedestrian_head" pos="0 0 1.6">
        <joint name="gaze_yaw" type="hinge" axis="0 0 1"/>
        <geom name="pedestrian_nose" type="sphere" size="0.06" pos="0 0.22 0"
              contype="0" conaffinity="0" material="mat_head" mass="0.1" group="1"/>
        <site name="pedestrian_gaze" pos="0 0.3 0" size="0.03" group="2"/>
        <!-- Camera looks along the head's +y (the gaze), up = +z; just outside the capsule. -->
        <camera name="pedestrian_eye" pos="0 0.3 0" xyaxes="1 0 0 0 0 1" fovy="90"/>
      </body>
    </body>

    <!-- Vehicle: box 4.5 x 1.8 x 1.5 m, drives towards -x. -->
    <body name="vehicle" pos="20 0 0">
      <freejoint name="vehicle_root"/>
      <geom name="vehicle_body" type="box" size="2.25 0.9 0.75" pos="0 0 0.75"
            contype="2" conaffinity="1" material="mat_vehicle" mass="1500"/>
      <site name="vehicle_front" pos="-2.25 0 0.5" size="0.05" group="2"/>
      <!-- Driver's eye at 1.2 m, looking along -x (forward), just ahead of the front face. -->
      <camera name="driver_eye" pos="-2.3 0 1.2" xyaxes="0 1 0 0 0 1" fovy="90"/>
    </body>
  </worldbody>
</mujoco>
