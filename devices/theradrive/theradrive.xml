<!--
  Haptic Theradrive (seed 004) with the planar patient arm of its section 3.1.

  The whole four-bar linkage lies in the horizontal x-y plane (all hinge axes along z), as in
  the MIT-Manus tabletop arm model the paper ported, so gravity does no work on it.

  * crank: the 1-DOF crank, radius 0.2 m, 270 deg of travel with mechanical stops (joint
    limits at +-135 deg); 0 rad = crank pointing straight up (+y), handle at r(-sin q, cos q).
  * rotor: the gearbox output (motor rotor and gears reflected through the 40:1 planetary
    gearbox as armature) on its own coaxial hinge. It is coupled to the crank only through
    the compliant torque limiter, which Python computes (eq. 3 of seed 004) and applies with
    qfrc_applied. The values of armature, frictionloss, gear and ctrlrange below are
    defaults; TheradriveSim overwrites them from its parameters.
  * handle: the crank-handle load cell is the force sensor at site "load_cell".
  * upper_arm / forearm: fixed shoulder, 25 cm 1.96 kg and 35 cm 1.54 kg links; the hand is
    attached to the handle by a connect equality that closes the four-bar linkage.
-->
<mujoco model="haptic_theradrive">
  <compiler angle="radian" autolimits="true"/>
  <option timestep="0.0005" integrator="implicitfast" gravity="0 0 -9.81"/>

  <default>
    <geom contype="0" conaffinity="0" rgba="0.7 0.7 0.7 1"/>
    <joint axis="0 0 1"/>
  </default>

  <worldbody>
    <body name="rotor" pos="0 0 -0.06">
      <joint name="rotor" type="hinge" armature="0.48" frictionloss="3.819"/>
      <geom name="rotor_hub" type="cylinder" size="0.03 0.02" mass="0.2"/>
    </body>

    <body name="crank" pos="0 0 0">
      <joint name="crank" type="hinge" range="-2.35619449 2.35619449"/>
      <geom name="crank_arm" type="capsule" fromto="0 0 0 0 0.2 0" size="0.012" mass="0.4"
            rgba="0.2 0.4 0.8 1"/>
      <body name="handle" pos="0 0.2 0">
        <geom name="grip" type="cylinder" size="0.015 0.04" mass="0.05" rgba="0.9 0.5 0.1 1"/>
        <site name="load_cell" pos="0 0 0"/>
      </body>
    </body>

    <body name="upper_arm" pos="-0.30 -0.20 0">
      <joint name="shoulder" type="hinge"/>
      <geom name="upper_arm" type="capsule" fromto="0 0 0 0.25 0 0" size="0.04" mass="1.96"
            rgba="0.9 0.75 0.6 1"/>
      <body name="forearm" pos="0.25 0 0">
        <joint name="elbow" type="hinge"/>
        <geom name="forearm" type="capsule" fromto="0 0 0 0.35 0 0" size="0.03" mass="1.54"
              rgba="0.9 0.75 0.6 1"/>
        <site name="hand" pos="0.35 0 0"/>
      </body>
    </body>
  </worldbody>

  <equality>
    <connect name="grip" site1="hand" site2="load_cell" solref="0.004 1"/>
  </equality>

  <actuator>
    <motor name="motor" joint="rotor" gear="6.2" ctrlrange="-8 8"/>
    <motor name="shoulder_torque" joint="shoulder" gear="1"/>
    <motor name="elbow_torque" joint="elbow" gear="1"/>
  </actuator>

  <sensor>
    <force name="load_cell" site="load_cell"/>
  </sensor>
</mujoco>
