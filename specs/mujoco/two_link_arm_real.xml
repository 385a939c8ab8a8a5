<!--
  The "real" arm that specs/two_link_arm_circle.yaml's uncertainty describes, as a physical
  object: the same geometry as two_link_arm.xml, but every link 15 % heavier (a payload spread
  along the links: mass 1.15 kg each, moments of inertia scaled alike, centres of mass where they
  were) and viscous friction 0.3 N m s/rad in both joints. The spec's remaining uncertainty, the
  disturbance torque 0.2 sin(5 t) on both joints, is not a physical property and is not modelled.

    link 1: 1.15 kg, 1.0 m, centre of mass 0.5 m from the shoulder, 1.15 * 1.0^2 / 12 kg m^2
    link 2: 1.15 kg, 0.8 m, centre of mass 0.4 m from the elbow,    1.15 * 0.8^2 / 12 kg m^2
  Vertical x-y plane, y up, gravity 9.81 m/s^2 along -y, hinge axes z.

  The joints are named "shoulder" and "elbow" (not like the spec's coordinates q1 and q2), so this
  model needs a map: simulation.mujoco.map.coordinates {q1: joint:shoulder, q2: joint:elbow}
  (the generalised forces then go to those joints' qfrc_applied), or actuators for the forces as
  below: {q1: actuator:shoulder_motor, q2: actuator:elbow_motor} (unit gear, unlimited).
-->
<mujoco model="two_link_arm_real">
  <compiler angle="radian" inertiafromgeom="false"/>
  <option timestep="0.0001" integrator="RK4" gravity="0 -9.81 0">
    <flag contact="disable"/>
  </option>
  <worldbody>
    <body name="upper_arm" pos="0 0 0">
      <joint name="shoulder" type="hinge" axis="0 0 1" pos="0 0 0" damping="0.3"/>
      <inertial pos="0.5 0 0" mass="1.15" diaginertia="1e-9 0.09583333333333333 0.09583333333333333"/>
      <geom type="capsule" fromto="0 0 0 1.0 0 0" size="0.02" contype="0" conaffinity="0"/>
      <body name="forearm" pos="1.0 0 0">
        <joint name="elbow" type="hinge" axis="0 0 1" pos="0 0 0" damping="0.3"/>
        <inertial pos="0.4 0 0" mass="1.15" diaginertia="1e-9 0.06133333333333333 0.06133333333333333"/>
        <geom type="capsule" fromto="0 0 0 0.8 0 0" size="0.02" contype="0" conaffinity="0"/>
        <site name="end_effector" pos="0.8 0 0"/>
      </body>
    </body>
  </worldbody>
  <actuator>
    <motor name="shoulder_motor" joint="shoulder" gear="1"/>
    <motor name="elbow_motor" joint="elbow" gear="1"/>
  </actuator>
</mujoco>
