<!--
  wmr-mj differential-drive robot with a swivel castor, on a floor. Holds the `paper` preset;
  other parameter sets are applied at load time through MjSpec (wmr_mj/model.py), so this is
  the only model file. Each number and its source: models/wmr/README.md.

  Frames: the chassis body frame sits at A (axle midpoint) at axle height, x forward, y left.
  Collision filter: robot geoms contype=2 conaffinity=1, world geoms contype=1 conaffinity=2,
  so the robot touches only the floor and the environment, never itself.
  What is seen is not what collides: the collision shapes (the chassis box, the wheel and castor
  spheres) are transparent, and the geoms of class "visual" (no contacts, no mass: each body's
  <inertial> alone sets its mass) draw an open frame through which the drive wheels, their marks
  and the castor show.
-->
<mujoco model="wmr">
  <compiler angle="radian" autolimits="true"/>
  <option timestep="0.001" integrator="Euler" cone="elliptic" impratio="10"/>

  <visual>
    <global offwidth="1280" offheight="720"/>
    <quality shadowsize="0"/>
  </visual>

  <asset>
    <texture name="grid" type="2d" builtin="checker" rgb1=".82 .82 .80" rgb2=".74 .74 .72"
             width="512" height="512" mark="edge" markrgb=".6 .6 .6"/>
    <material name="grid" texture="grid" texrepeat="1 1" texuniform="true"/>
    <!-- low specular: under the overhead light a top view would otherwise wash the colours out -->
    <material name="body" rgba=".20 .45 .80 1" specular="0.1"/>
    <material name="tyre" rgba=".12 .12 .12 1" specular="0.1"/>
    <material name="castor" rgba=".85 .45 .10 1" specular="0.1"/>
    <material name="mark" rgba="1 .85 .10 1" specular="0.1"/>
    <material name="metal" rgba=".6 .6 .62 1" specular="0.1"/>
  </asset>

  <default>
    <default class="robot">
      <geom contype="2" conaffinity="1" condim="3" friction="1 0.005 0.0001" solref="0.005 1"/>
      <default class="visual">
        <geom contype="0" conaffinity="0" group="1" mass="0"/>
      </default>
    </default>
  </default>

  <worldbody>
    <light name="sun" pos="0 0 20" dir="0 0 -1" directional="true" castshadow="false"/>
    <geom name="floor" type="plane" size="0 0 0.05" material="grid" contype="1" conaffinity="2"
          condim="3" friction="1 0.005 0.0001" solref="0.005 1"/>

    <body name="chassis" pos="0 0 0.1">
      <freejoint name="root"/>
      <inertial pos="0.49418128654970767 0 0" mass="34.2"
                diaginertia="0.47424 8.75408957602339 9.19184957602339"/>
      <site name="A" pos="0 0 0" size="0.02" rgba="1 .2 .2 1"/>
      <site name="P" pos="0.5 0 0" size="0.03" rgba="1 .8 0 1"/>
      <geom name="chassis" class="robot" type="box" pos="0.75 0 0" size="0.95 0.2 0.04"
            rgba="0 0 0 0" mass="0"/>
      <!-- the frame drawn inside the collision box: side rails, end bars, a deck between the
           drive wheels and the castor, a nose at the front; sized by model.py::apply_params -->
      <geom name="rail_right_visual" class="visual" type="box" pos="0.75 -0.175 0"
            size="0.95 0.025 0.04" material="body"/>
      <geom name="rail_left_visual" class="visual" type="box" pos="0.75 0.175 0"
            size="0.95 0.025 0.04" material="body"/>
      <geom name="rear_bar_visual" class="visual" type="box" pos="-0.175 0 0"
            size="0.025 0.2 0.04" material="body"/>
      <geom name="front_bar_visual" class="visual" type="box" pos="1.675 0 0"
            size="0.025 0.2 0.04" material="body"/>
      <geom name="deck_visual" class="visual" type="box" pos="0.77 0 0"
            size="0.62 0.2 0.02" material="body"/>
      <geom name="nose_visual" class="visual" type="box" pos="1.675 0 0.04"
            size="0.025 0.1 0.005" material="mark"/>
      <geom name="axle_visual" class="visual" type="capsule" fromto="0 -0.02 0 0 0.02 0"
            size="0.01" material="metal"/>

      <body name="wheel_right" pos="0 -0.02 0">
        <joint name="wheel_right" type="hinge" axis="0 1 0"/>
        <inertial pos="0 0 0" mass="0.8" diaginertia="0.00409 0.00818 0.00409"/>
        <geom name="wheel_right" class="robot" type="sphere" size="0.1" mass="0" rgba="0 0 0 0"/>
        <geom name="wheel_right_visual" class="visual" type="cylinder" size="0.1 0.008"
              euler="1.5707963267948966 0 0" material="tyre"/>
        <!-- a spoke across the tyre, a little proud of both faces, so that rolling shows -->
        <geom name="wheel_right_mark" class="visual" type="box" size="0.08 0.0096 0.012"
              material="mark"/>
      </body>
      <body name="wheel_left" pos="0 0.02 0">
        <joint name="wheel_left" type="hinge" axis="0 1 0"/>
        <inertial pos="0 0 0" mass="0.8" diaginertia="0.00409 0.00818 0.00409"/>
        <geom name="wheel_left" class="robot" type="sphere" size="0.1" mass="0" rgba="0 0 0 0"/>
        <geom name="wheel_left_visual" class="visual" type="cylinder" size="0.1 0.008"
              euler="1.5707963267948966 0 0" material="tyre"/>
        <!-- a spoke across the tyre, a little proud of both faces, so that rolling shows -->
        <geom name="wheel_left_mark" class="visual" type="box" size="0.08 0.0096 0.012"
              material="mark"/>
      </body>

      <body name="castor_fork" pos="1.5 0 0">
        <joint name="castor_swivel" type="hinge" axis="0 0 1" damping="0.0001"/>
        <inertial pos="0 0 0" mass="0.1" diaginertia="1e-4 1e-4 1e-4"/>
        <geom name="castor_fork_visual" class="visual" type="capsule" fromto="0 0 0 -0.01 0 -0.05"
              size="0.008" material="metal"/>
        <body name="castor_wheel" pos="-0.01 0 -0.05">
          <joint name="castor_roll" type="hinge" axis="0 1 0"/>
          <inertial pos="0 0 0" mass="0.1" diaginertia="6.25e-05 0.000125 6.25e-05"/>
          <geom name="castor_wheel" class="robot" type="sphere" size="0.05" mass="0"
                rgba="0 0 0 0"/>
          <geom name="castor_wheel_visual" class="visual" type="cylinder" size="0.05 0.01"
                euler="1.5707963267948966 0 0" material="castor"/>
          <geom name="castor_wheel_mark" class="visual" type="box" size="0.04 0.012 0.006"
                material="mark"/>
        </body>
      </body>
    </body>
  </worldbody>

  <actuator>
    <!-- wheel torque motors, N m; unlimited, as the paper's ideal actuators -->
    <motor name="wheel_right" joint="wheel_right" gear="1"/>
    <motor name="wheel_left" joint="wheel_left" gear="1"/>
  </actuator>

  <sensor>
    <!-- the AFC torque sensors: they see the motor torque, not qfrc_applied (the disturbance) -->
    <actuatorfrc name="torque_right" actuator="wheel_right"/>
    <actuatorfrc name="torque_left" actuator="wheel_left"/>
    <jointvel name="speed_right" joint="wheel_right"/>
    <jointvel name="speed_left" joint="wheel_left"/>
    <framepos name="chassis_pos" objtype="site" objname="A"/>
    <framequat name="chassis_quat" objtype="site" objname="A"/>
    <framepos name="p_pos" objtype="site" objname="P"/>
    <!-- contacts of the robot with anything, and with the floor: the difference is the number of
         its contacts with an environment (roundabout barriers, island), counted by the plant -->
    <contact name="touch_all" subtree1="chassis" data="found"/>
    <contact name="touch_floor" subtree1="chassis" geom2="floor" data="found"/>
  </sensor>
</mujoco>
