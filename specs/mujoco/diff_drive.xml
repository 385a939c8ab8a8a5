<!--
  One differential-drive robot for specs/unicycle_circle.yaml (robot r1).

  Written from the physical description of a differential-drive robot (the robot parameters of
  specs/unicycle_circle.yaml), not from the spec's equations: a chassis on a free joint, two wheels on hinges
  driven by torque motors (gear 1: ctrl is the wheel torque in N m, the spec's input of the same
  name), two ball casters (front and rear, low friction: priority 1, sliding friction 0.01), tyres
  and casters in contact with a plane (friction 1, MuJoCo's default). The spec's model ignores what
  MuJoCo has here: wheel slip, the wheels' inertia (their spin), the casters' friction and the
  contact compliance; the robust terms must absorb them. Bodies are named like the spec's robots
  and motors like its inputs, so `ukgen simulate SPEC --mjcf THIS.xml` needs no map (the robot's
  x_i, y_i, th_i are the body's origin, the axle centre, and its heading).
-->
<mujoco model="diff_drive">
  <compiler angle="radian" inertiafromgeom="false"/>
  <option timestep="0.0005" integrator="implicitfast" gravity="0 0 -9.81"/>
  <worldbody>
    <geom name="floor" type="plane" size="0 0 0.05" rgba="0.8 0.8 0.8 1"/>
    <!-- robot r1: 4 kg in all (chassis 3.7 kg, two wheels 0.15 kg), yaw inertia about the
         axle centre 0.06 kg m^2 (chassis 0.0554825 + wheels 0.0045175), wheel radius 0.05 m,
         half axle 0.12 m, wheel bearing damping 0.000625 N m s/rad (speed damping 2 d / r^2 = 0.5 N s/m,
         yaw damping 2 d b^2 / r^2 = 0.0072 N m s/rad; the spec says 0.01), motors limited to
         0.8 N m -->
    <body name="r1" pos="0 0 0.05">
      <freejoint name="r1_free"/>
      <inertial pos="0 0 0.02" mass="3.7" diaginertia="0.02496712 0.0310702 0.0554825"/>
      <geom name="r1_deck" type="box" size="0.1 0.09 0.015" pos="0 0 0.03" rgba="0.3 0.4 0.8 1"/>
      <geom name="r1_caster_front" type="sphere" size="0.02" pos="0.1 0 -0.03" priority="1" friction="0.01 0.005 0.0001"/>
      <geom name="r1_caster_rear" type="sphere" size="0.02" pos="-0.1 0 -0.03" priority="1" friction="0.01 0.005 0.0001"/>
      <body name="r1_wheel_R" pos="0 -0.12 0">
        <joint name="r1_wheel_R" type="hinge" axis="0 1 0" damping="0.000625"/>
        <inertial pos="0 0 0" mass="0.15" diaginertia="9.875e-05 0.0001875 9.875e-05"/>
        <geom name="r1_tyre_R" type="cylinder" size="0.05 0.01" euler="1.5707963267948966 0 0" rgba="0.1 0.1 0.1 1"/>
      </body>
      <body name="r1_wheel_L" pos="0 0.12 0">
        <joint name="r1_wheel_L" type="hinge" axis="0 1 0" damping="0.000625"/>
        <inertial pos="0 0 0" mass="0.15" diaginertia="9.875e-05 0.0001875 9.875e-05"/>
        <geom name="r1_tyre_L" type="cylinder" size="0.05 0.01" euler="1.5707963267948966 0 0" rgba="0.1 0.1 0.1 1"/>
      </body>
    </body>
  </worldbody>
  <actuator>
    <motor name="r1_tau_R" joint="r1_wheel_R" gear="1" ctrllimited="true" ctrlrange="-0.8 0.8"/>
    <motor name="r1_tau_L" joint="r1_wheel_L" gear="1" ctrllimited="true" ctrlrange="-0.8 0.8"/>
  </actuator>
</mujoco>
