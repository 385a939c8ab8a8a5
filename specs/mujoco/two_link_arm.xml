<!--
  The planar two-link arm of specs/two_link_arm_circle.yaml, described as a physical object
  (nominal parameters), for the independent check of that spec's M(q), C(q, q') q' and G(q).

  Two uniform thin rods joined by hinges, moving in the vertical x-y plane (y up, gravity
  9.81 m/s^2 along -y; the hinge axes are z, out of the plane):
    link 1 (upper arm): mass 1.0 kg, length 1.0 m, centre of mass at its middle (0.5 m from the
            shoulder), moment of inertia about the centre of mass and the z axis m l^2 / 12 =
            1/12 kg m^2; pivoted at the world origin (joint q1: the angle from the horizontal x axis).
    link 2 (forearm):   mass 1.0 kg, length 0.8 m, centre of mass at 0.4 m from the elbow,
            m l^2 / 12 = 0.64/12 kg m^2 about its centre; pivoted at the far end of link 1
            (joint q2: the angle relative to link 1).
  The joints are named like the spec's coordinates, so `ukgen simulate ... --plant mujoco --mjcf
  specs/mujoco/two_link_arm.xml` needs no map. No friction, no armature, no contacts (the geoms
  are for viewing only and carry no mass: the inertias are given explicitly). The rods' inertia
  about their own long axis (x) is 0 for a thin rod; MuJoCo needs it positive, so it is 1e-9 (it
  never enters: every joint turns about z).
-->
<mujoco model="two_link_arm">
  <compiler angle="radian" inertiafromgeom="false"/>
  <option timestep="0.0001" integrator="RK4" gravity="0 -9.81 0">
    <flag contact="disable"/>
  </option>
  <worldbody>
    <body name="upper_arm" pos="0 0 0">
      <joint name="q1" type="hinge" axis="0 0 1" pos="0 0 0"/>
      <inertial pos="0.5 0 0" mass="1.0" diaginertia="1e-9 0.08333333333333333 0.08333333333333333"/>
      <geom type="capsule" fromto="0 0 0 1.0 0 0" size="0.02" contype="0" conaffinity="0"/>
      <body name="forearm" pos="1.0 0 0">
        <joint name="q2" type="hinge" axis="0 0 1" pos="0 0 0"/>
        <inertial pos="0.4 0 0" mass="1.0" diaginertia="1e-9 0.05333333333333334 0.05333333333333334"/>
        <geom type="capsule" fromto="0 0 0 0.8 0 0" size="0.02" contype="0" conaffinity="0"/>
        <site name="end_effector" pos="0.8 0 0"/>
      </body>
    </body>
  </worldbody>
</mujoco>
