<!--
  mjcoop vehicle: a compact four-wheel in-wheel-motor EV.

  The car only: models/scene.xml adds the road and lights. Every number here is the
  nominal value of mjcoop/params.py (the single source of truth, documented in the
  README's parameter table); mjcoop.model re-applies params.py through mujoco.MjSpec at
  load time, so scenario overrides change the model without editing this file, and
  tests/test_model.py checks that this file and params.py agree.

  Frames: x forward, y left, z up; SI units (m, kg, s, N, rad).
  The chassis body frame sits on the road, under the centre of mass of the whole car,
  at static ride height. Tyre forces (vertical, longitudinal, lateral) are not MuJoCo
  contacts: the tyre-force callback (mjcoop/tire.py) computes them from the wheel
  kinematics and applies them at the contact point each step, and mjcoop.model turns
  MuJoCo's contacts off. The tyre geoms collide only so that the plain viewer
  (python -m mujoco.viewer --mjcf models/scene.xml), which has no tyre callback, shows
  the car standing on the road.
  Brakes are the spin joints' friction loss, set each step from caliper pressure (eq 6):
  MuJoCo's friction-loss constraint only opposes rotation and holds a stopped wheel.
-->
<mujoco model="mjcoop_vehicle">
  <compiler angle="radian" autolimits="true"/>

  <option timestep="0.001" integrator="implicitfast" gravity="0 0 -9.81"/>

  <default>
    <default class="car">
      <geom contype="0" conaffinity="0" group="1" density="0"/>
      <site group="4" size="0.02"/>
      <!-- Suspension: slide along the chassis z axis. Stiffness 24 kN/m gives ~1.3-1.5 Hz
           ride; springref holds the static corner load so that qpos = 0 at rest. -->
      <default class="suspension">
        <joint type="slide" axis="0 0 1" range="-0.10 0.10" stiffness="24000"
               damping="1800"/>
        <default class="suspension_rear">
          <joint damping="1600"/>
        </default>
      </default>
      <!-- Steering: hinge about the kingpin (vertical through the wheel centre), held by a
           stiff position servo. -->
      <default class="steer">
        <joint type="hinge" axis="0 0 1" range="-0.6 0.6" damping="20"/>
        <position kp="20000" kv="400" ctrlrange="-0.6 0.6"/>
      </default>
      <!-- Wheel spin about the axle (y). armature = N^2 J_rotor = 5^2 * 0.012 kg m^2:
           the reduction gear reflects the motor rotor inertia onto the wheel. -->
      <default class="spin">
        <joint type="hinge" axis="0 1 0" armature="0.30" damping="0"
               solreffriction="0.004 1" solimpfriction="0.99 0.999 0.001"/>
        <!-- In-wheel motor: ctrl is rotor torque in N m (+-125), gear 5 to the wheel. -->
        <motor gear="5" ctrlrange="-125 125"/>
      </default>
      <default class="wheel_visual">
        <geom type="cylinder" size="0.31 0.0975" euler="1.5707963 0 0" rgba="0.1 0.1 0.1 1"
              contype="1" conaffinity="1"/>
      </default>
      <default class="hub_visual">
        <geom type="cylinder" size="0.19 0.1" euler="1.5707963 0 0" rgba="0.6 0.6 0.65 1"/>
      </default>
    </default>
  </default>

  <worldbody>
    <body name="chassis" pos="0 0 0" childclass="car">
      <freejoint name="chassis"/>
      <!-- Sprung mass 1240 kg; its centre of mass is placed so that the whole car's
           centre of mass lies at x = 0 and h_g = 0.55 m above the road. -->
      <inertial pos="0.02 0 0.5827" mass="1240" diaginertia="450 1900 2100"/>
      <geom name="body_lower" type="box" size="1.95 0.80 0.2" pos="-0.1 0 0.62"
            rgba="0.15 0.35 0.7 1"/>
      <geom name="body_upper" type="box" size="1.0 0.72 0.22" pos="-0.3 0 1.04"
            rgba="0.15 0.35 0.7 0.8"/>
      <site name="imu" pos="0 0 0.55"/>

      <body name="corner_fl" pos="1.12 0.75 0.2946">
        <joint name="susp_fl" class="suspension" springref="-0.1441"/>
        <inertial pos="0 0 0" mass="2" diaginertia="0.05 0.05 0.05"/>
        <body name="knuckle_fl">
          <joint name="steer_fl" class="steer"/>
          <inertial pos="0 0 0" mass="20" diaginertia="0.4 0.3 0.4"/>
          <body name="wheel_fl">
            <joint name="spin_fl" class="spin"/>
            <inertial pos="0 0 0" mass="18" diaginertia="0.5 0.9 0.5"/>
            <geom name="tyre_fl" class="wheel_visual"/>
            <geom name="hub_fl" class="hub_visual"/>
            <site name="wheel_fl"/>
          </body>
        </body>
      </body>

      <body name="corner_fr" pos="1.12 -0.75 0.2946">
        <joint name="susp_fr" class="suspension" springref="-0.1441"/>
        <inertial pos="0 0 0" mass="2" diaginertia="0.05 0.05 0.05"/>
        <body name="knuckle_fr">
          <joint name="steer_fr" class="steer"/>
          <inertial pos="0 0 0" mass="20" diaginertia="0.4 0.3 0.4"/>
          <body name="wheel_fr">
            <joint name="spin_fr" class="spin"/>
            <inertial pos="0 0 0" mass="18" diaginertia="0.5 0.9 0.5"/>
            <geom name="tyre_fr" class="wheel_visual"/>
            <geom name="hub_fr" class="hub_visual"/>
            <site name="wheel_fr"/>
          </body>
        </body>
      </body>

      <body name="corner_rl" pos="-1.43 0.75 0.2979">
        <joint name="susp_rl" class="suspension_rear" springref="-0.1093"/>
        <inertial pos="0 0 0" mass="2" diaginertia="0.05 0.05 0.05"/>
        <body name="knuckle_rl">
          <inertial pos="0 0 0" mass="20" diaginertia="0.4 0.3 0.4"/>
          <body name="wheel_rl">
            <joint name="spin_rl" class="spin"/>
            <inertial pos="0 0 0" mass="18" diaginertia="0.5 0.9 0.5"/>
            <geom name="tyre_rl" class="wheel_visual"/>
            <geom name="hub_rl" class="hub_visual"/>
            <site name="wheel_rl"/>
          </body>
        </body>
      </body>

      <body name="corner_rr" pos="-1.43 -0.75 0.2979">
        <joint name="susp_rr" class="suspension_rear" springref="-0.1093"/>
        <inertial pos="0 0 0" mass="2" diaginertia="0.05 0.05 0.05"/>
        <body name="knuckle_rr">
          <inertial pos="0 0 0" mass="20" diaginertia="0.4 0.3 0.4"/>
          <body name="wheel_rr">
            <joint name="spin_rr" class="spin"/>
            <inertial pos="0 0 0" mass="18" diaginertia="0.5 0.9 0.5"/>
            <geom name="tyre_rr" class="wheel_visual"/>
            <geom name="hub_rr" class="hub_visual"/>
            <site name="wheel_rr"/>
          </body>
        </body>
      </body>
    </body>
  </worldbody>

  <actuator>
    <motor name="motor_fl" joint="spin_fl" class="spin"/>
    <motor name="motor_fr" joint="spin_fr" class="spin"/>
    <motor name="motor_rl" joint="spin_rl" class="spin"/>
    <motor name="motor_rr" joint="spin_rr" class="spin"/>
    <position name="steer_fl" joint="steer_fl" class="steer"/>
    <position name="steer_fr" joint="steer_fr" class="steer"/>
  </actuator>

  <sensor>
    <accelerometer name="imu_acc" site="imu"/>
    <gyro name="imu_gyro" site="imu"/>
  </sensor>
</mujoco>
