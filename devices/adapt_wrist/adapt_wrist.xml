<!-- ADAPT robot of seed 000 §II-B: a 3-DOF wrist (yaw, pitch, roll) on a 1-DOF vertical linear
     actuator, a master plate with a 6-axis F/T sensor and a tool rack of six slots.
     Actuator ctrl is motor current (A); gear is the torque (force) constant at the output.
     Joint friction, damping and armature make the drives hard to backdrive, as the paper's
     AMTEC modules are. Contacts are off: nothing in the tasks touches anything but the hand. -->
<mujoco model="adapt_wrist">
  <compiler angle="radian" autolimits="true"/>
  <option timestep="0.0005" integrator="implicitfast"/>
  <default>
    <geom contype="0" conaffinity="0"/>
    <joint solreffriction="0.001 1" solimpfriction="0.99 0.999 0.001"/>
  </default>
  <worldbody>
    <geom name="table" type="box" size="0.4 0.4 0.01" pos="0.3 0 0" rgba="0.6 0.5 0.4 1"/>
    <body name="column" pos="0 0 0.01">
      <geom type="box" size="0.05 0.05 0.35" pos="0 0 0.35" rgba="0.5 0.5 0.55 1"/>
      <body name="carriage" pos="0 0 0.40">
        <joint name="lift" type="slide" axis="0 0 1" range="-0.25 0.2" damping="40" frictionloss="15" armature="8"/>
        <inertial pos="0 0 0" mass="3.0" diaginertia="0.02 0.02 0.02"/>
        <geom type="box" size="0.06 0.06 0.05" rgba="0.3 0.3 0.35 1"/>
        <body name="yaw_link" pos="0.1 0 0">
          <joint name="wrist_yaw" type="hinge" axis="0 0 1" range="-3.3 3.3" damping="2" frictionloss="1.5" armature="0.6"/>
          <inertial pos="0 0 0" mass="1.2" diaginertia="0.004 0.004 0.003"/>
          <geom type="cylinder" size="0.04 0.04" rgba="0.2 0.4 0.8 1"/>
          <body name="pitch_link" pos="0.15 0 0">
            <joint name="wrist_pitch" type="hinge" axis="0 1 0" range="-0.4 1.9" damping="2" frictionloss="1.5" armature="0.6"/>
            <inertial pos="0.06 0 0" mass="1.0" diaginertia="0.002 0.004 0.004"/>
            <geom type="capsule" fromto="0 0 0 0.12 0 0" size="0.035" rgba="0.2 0.4 0.8 1"/>
            <body name="roll_link" pos="0.12 0 0">
              <joint name="wrist_roll" type="hinge" axis="1 0 0" range="-3.1 3.1" damping="0.3" frictionloss="0.8" armature="0.03"/>
              <inertial pos="0.03 0 0" mass="0.6" diaginertia="0.0008 0.001 0.001"/>
              <geom type="cylinder" fromto="0 0 0 0.05 0 0" size="0.03" rgba="0.8 0.8 0.8 1"/>
              <body name="master_plate" pos="0.06 0 0">
                <site name="master_site" size="0.005"/>
                <body name="tool_mount" pos="0.015 0 0">
                  <inertial pos="0.02 0 0" mass="0.01" diaginertia="1e-6 1e-6 1e-6"/>
                  <site name="ft_site" size="0.004"/>
                  <geom name="mounted_doorknob" type="sphere" pos="0.04 0 0" size="0.03" rgba="0.8 0.6 0.2 0"/>
                  <geom name="mounted_jar" type="cylinder" fromto="0.01 0 0 0.07 0 0" size="0.04" rgba="0.3 0.7 0.9 0"/>
                  <geom name="mounted_doorbell" type="cylinder" fromto="0.01 0 0 0.03 0 0" size="0.025" rgba="0.9 0.2 0.2 0"/>
                  <geom name="mounted_faucet" type="capsule" fromto="0.03 -0.05 0 0.03 0.05 0" size="0.012" rgba="0.7 0.7 0.7 0"/>
                </body>
              </body>
            </body>
          </body>
        </body>
      </body>
    </body>
    <body name="slot_0"><site name="plate_0" size="0.005"/><geom name="rack_0" type="sphere" pos="0 0 -0.04" size="0.03" rgba="0.8 0.6 0.2 1"/></body>
    <body name="slot_1"><site name="plate_1" size="0.005"/><geom name="rack_1" type="cylinder" fromto="0 0 -0.01 0 0 -0.07" size="0.04" rgba="0.3 0.7 0.9 1"/></body>
    <body name="slot_2"><site name="plate_2" size="0.005"/><geom name="rack_2" type="cylinder" fromto="0 0 -0.01 0 0 -0.03" size="0.025" rgba="0.9 0.2 0.2 1"/></body>
    <body name="slot_3"><site name="plate_3" size="0.005"/><geom name="rack_3" type="capsule" fromto="-0.05 0 -0.03 0.05 0 -0.03" size="0.012" rgba="0.7 0.7 0.7 1"/></body>
    <body name="slot_4"><site name="plate_4" size="0.005"/></body>
    <body name="slot_5"><site name="plate_5" size="0.005"/></body>
  </worldbody>
  <actuator>
    <motor name="lift_motor" joint="lift" gear="120"/>
    <motor name="yaw_motor" joint="wrist_yaw" gear="10"/>
    <motor name="pitch_motor" joint="wrist_pitch" gear="10"/>
    <motor name="roll_motor" joint="wrist_roll" gear="2"/>
  </actuator>
  <sensor>
    <force name="ft_force" site="ft_site"/>
    <torque name="ft_torque" site="ft_site"/>
  </sensor>
</mujoco>
