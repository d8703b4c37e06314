<!--
  Pneu-WREX (seed 002) reduced to what its controller uses: the hand position x = [x, y, z] in
  the shoulder frame of Fig. 3 (origin at the impaired shoulder, x to the subject's right,
  y forward, z up). theta_z (forearm orientation) is left out: the regressor of eq. 10 of seed
  002 is 3 x 360, so the controller neither measures nor commands it.

  * orthosis: the moving mass of the exoskeleton reflected to the cuff, on three slide joints
    whose ranges are the mechanical workspace stops. gravcomp="1": Pneu-WREX balances its own
    weight with a spring (section II-A of seed 002).
  * cuff: the patient's arm at the forearm cuff. Its effective inertia is the body mass
    (overwritten by PneuWrexSim); gravcomp="1" too, because the arm's weight, its tone and the
    patient's voluntary force are applied by Python as Cartesian joint forces (qfrc_applied on
    the three slides), so the weight is a per-patient parameter.
  * actuators: the pneumatic cylinders as force sources along x, y, z, with first-order
    activation dynamics (dyntype filter, time constant 1/(2 pi 6 Hz) = 26.5 ms, overwritten from
    the parameters) and saturation (ctrlrange, overwritten).
-->
<mujoco model="pneu_wrex">
  <compiler angle="radian" autolimits="true"/>
  <option timestep="0.0005" integrator="implicitfast" gravity="0 0 -9.81"/>

  <default>
    <geom contype="0" conaffinity="0" rgba="0.7 0.7 0.7 1"/>
    <joint type="slide" damping="0.5" limited="true"/>
    <general gear="1" ctrllimited="true" ctrlrange="-60 60" dyntype="filter" dynprm="0.0265"
             gainprm="1"/>
  </default>

  <worldbody>
    <body name="orthosis" pos="0 0 0" gravcomp="1">
      <joint name="x" axis="1 0 0" range="-0.50 0.30"/>
      <joint name="y" axis="0 1 0" range="0.05 0.55"/>
      <joint name="z" axis="0 0 1" range="-0.45 0.05"/>
      <geom name="frame" type="box" size="0.03 0.03 0.03" mass="1.0" rgba="0.2 0.4 0.8 1"/>
      <body name="cuff" pos="0 0 0" gravcomp="1">
        <geom name="forearm" type="capsule" fromto="0 -0.25 0 0 0 0" size="0.035" mass="2.0"
              rgba="0.9 0.75 0.6 1"/>
        <site name="cuff" pos="0 0 0"/>
      </body>
    </body>
  </worldbody>

  <actuator>
    <general name="fx" joint="x"/>
    <general name="fy" joint="y"/>
    <general name="fz" joint="z"/>
  </actuator>
</mujoco>
