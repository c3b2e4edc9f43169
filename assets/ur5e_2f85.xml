<!--
  UR5e arm with a Robotiq 2F-85-sized parallel gripper, written for qvec-arms.

  Kinematics: Universal Robots UR5e DH parameters (d1 0.1625, a2 0.425, a3 0.3922,
  d4 0.1333, d5 0.0997, d6 0.0996 m) laid out as in MuJoCo Menagerie's universal_robots_ur5e
  (body offsets shoulder z 0.163, upper arm y 0.138, forearm y -0.131 z 0.425, wrist 1 z 0.392,
  wrist 2 y 0.127, wrist 3 z 0.0997, flange y 0.0996). Link masses and inertias: UR5e published
  figures as used by Menagerie and robosuite (3.7, 8.393, 2.275, 1.219, 1.219, 0.1889 kg).
  Joint armature, damping and friction loss: robosuite 1.5's UR5e (reflected rotor inertia of
  the harmonic drives), so the joint dynamics match the paper's simulator.

  Collision: the arm links never touch anything in this task, so they carry visual capsules only
  (contype/conaffinity 0); only the finger pads collide (with the pot handles). This keeps the
  contact count at a handful, which is what makes the scene fast.

  Actuators: the six arm joints are torque motors (torque limits 150 N m for joints 1-3, 28 N m
  for 4-6, the UR5e ratings); the controller in sim_bridge computes their torques every physics
  step (robosuite's JOINT_VELOCITY scheme). Each finger has a position actuator.

  Units: m, kg, s, rad. Loaded twice into the scene with <attach prefix="left_"/"right_">.
-->
<mujoco model="ur5e_2f85">
  <compiler angle="radian" autolimits="true"/>

  <default>
    <default class="ur5e">
      <joint axis="0 1 0" range="-6.28319 6.28319" damping="0.001" frictionloss="0.01"/>
      <motor ctrlrange="-150 150"/>
      <geom type="capsule" contype="0" conaffinity="0" group="2" rgba="0.7 0.7 0.7 1" mass="0"/>
      <site size="0.005" rgba="1 0 0 0.5" group="4"/>
      <default class="size3">
        <!-- rotor inertia as in robosuite's UR5e: joints 1-3 carry the large drives -->
        <default class="size3_limited">
          <joint range="-3.1415 3.1415"/>
        </default>
      </default>
      <default class="size1">
        <motor ctrlrange="-28 28"/>
      </default>
      <default class="link_dark">
        <geom rgba="0.2 0.2 0.25 1"/>
      </default>
    </default>

    <!-- 2F-85-sized gripper: 85 mm stroke split over two fingers of 42.5 mm. -->
    <default class="gripper">
      <geom contype="0" conaffinity="0" group="2" rgba="0.15 0.15 0.15 1" mass="0"/>
      <!-- Finger slides. The damping stands for the drive's speed limit: at the force cap the
           fingers close at 0.1 m/s (the 2F-85 closes at 20-150 mm/s), so they meet a handle
           at 0.2 mm per step instead of tunnelling through it (the reset starts them on the
           bar, so closing speed matters only for a grasp that opened).
           Armature 0.5 kg: the drive's reflected inertia (worm gear and linkage) seen at the
           finger. Earlier this was compiled at 0.05 and raised to 0.5 in Rust after compiling,
           because compiled at 0.5 the pot was knocked out at the first squeeze; that was the
           capped line search (scene option), not the armature: with the solver at MuJoCo's
           defaults, 0.5 compiled here held every grasp of a 100-seed audit (docs/scene.md).
           Each finger travels 65 mm, more than the 42.5 mm half-stroke: on a handle the two
           force-limited fingers then float together +-3 cm along the closing axis. That float
           stands in for the compliance of a real dual-arm grasp (finger flex, wrist
           compliance); without it two stiff arms whose grip points drift a few cm apart or
           together during a lift crush or drop the pot (measured: drops in 2 of 12 one-arm
           lifts with a 42.5 mm travel, none in 16 with 65 mm). -->
      <joint type="slide" axis="1 0 0" range="0 0.065" armature="0.5" damping="300"/>
      <!-- Position servo commanded past the closed stop: on a handle the force saturates at
           forcerange, a constant 30 N per finger like the 2F-85's force setting, equal on both
           fingers so closing does not shove the pot. (60 N and 100 N grips were less stable:
           the two arms then squeeze the pot hard enough to buckle it out of the grasp.) -->
      <position kp="4000" ctrlrange="0 0.1" forcerange="-30 30"/>
      <default class="pad">
        <!-- Fingerpads 8 x 20 x 34 mm (2F-85 pads are 20 x 2 x 33.5 mm; thickened for a
             robust box-box contact). Friction as robosuite's pads/handles; the contact time constant is
             2 timesteps (the stiffest MuJoCo recommends) so a 30 N grip sinks < 0.5 mm. -->
        <geom type="box" size="0.004 0.01 0.017" contype="2" conaffinity="0" condim="3"
              friction="1 0.005 0.0001" solref="0.004 1" solimp="0.95 0.99 0.001"
              rgba="0.35 0.35 0.4 1" group="3"/>
      </default>
    </default>
  </default>

  <worldbody>
    <!-- Base frame: z up, arm facing the base's +y after the scene's mount rotation. -->
    <body name="base" childclass="ur5e">
      <inertial mass="1.46" pos="0 0 0" diaginertia="0.00443 0.00443 0.0072"/>
      <geom class="link_dark" type="cylinder" size="0.075 0.02" pos="0 0 0.02"/>
      <body name="shoulder_link" pos="0 0 0.163">
        <inertial mass="3.7" pos="0 0 0" diaginertia="0.0102675 0.0102675 0.00666"/>
        <joint name="shoulder_pan" axis="0 0 1" armature="5.0"/>
        <geom size="0.06 0.06" pos="0 0 -0.04"/>
        <body name="upper_arm_link" pos="0 0.138 0" quat="1 0 1 0">
          <inertial mass="8.393" pos="0 0 0.2125" diaginertia="0.133886 0.133886 0.0151074"/>
          <joint name="shoulder_lift" armature="2.5"/>
          <geom pos="0 -0.04 0" quat="1 1 0 0" size="0.06 0.06"/>
          <geom size="0.05 0.2" pos="0 0 0.2"/>
          <body name="forearm_link" pos="0 -0.131 0.425">
            <inertial mass="2.275" pos="0 0 0.196" diaginertia="0.0311796 0.0311796 0.004095"/>
            <joint name="elbow" class="size3_limited" armature="1.667"/>
            <geom class="link_dark" pos="0 0.08 0" quat="1 1 0 0" size="0.055 0.06"/>
            <geom size="0.038 0.19" pos="0 0 0.2"/>
            <body name="wrist_1_link" pos="0 0 0.392" quat="1 0 1 0">
              <inertial mass="1.219" pos="0 0.127 0" diaginertia="0.0025599 0.0025599 0.0021942"/>
              <joint name="wrist_1" armature="1.25"/>
              <geom class="link_dark" pos="0 0.05 0" quat="1 1 0 0" size="0.04 0.07"/>
              <body name="wrist_2_link" pos="0 0.127 0">
                <inertial mass="1.219" pos="0 0 0.1" diaginertia="0.0025599 0.0025599 0.0021942"/>
                <joint name="wrist_2" axis="0 0 1" armature="1.0"/>
                <geom size="0.04 0.06" pos="0 0 0.04"/>
                <body name="wrist_3_link" pos="0 0 0.0997">
                  <inertial mass="0.1889" pos="0 0.0771683 0" quat="1 0 0 1"
                            diaginertia="0.000132134 9.90863e-05 9.90863e-05"/>
                  <joint name="wrist_3" armature="0.833"/>
                  <geom class="link_dark" pos="0 0.07 0" quat="1 1 0 0" size="0.04 0.02"/>
                  <!-- Flange, 0.0996 m out; tool z axis = wrist 3's y axis. -->
                  <body name="gripper" pos="0 0.0996 0" quat="-1 1 0 0" childclass="gripper">
                    <!-- Gripper body: 2F-85 coupling + housing, lumped (~0.16 kg as in robosuite's
                         model, whose mass sits mostly in the fingers' links). -->
                    <inertial mass="0.12" pos="0 0 0.05" diaginertia="0.0002 0.0002 0.0001"/>
                    <geom type="cylinder" size="0.038 0.02" pos="0 0 0.02"/>
                    <geom type="box" size="0.05 0.02 0.025" pos="0 0 0.065"/>
                    <!-- Grip point: 0.145 m along the tool axis (robosuite's grip site). -->
                    <site name="grip" pos="0 0 0.145" size="0.008"/>
                    <!-- Fingers close along the gripper's x axis, which the UR5e's default
                         pose points along world y: across the handle bars. -->
                    <body name="finger_a" pos="0 0 0">
                      <inertial mass="0.02" pos="-0.0465 0 0.12" diaginertia="1e-5 1e-5 1e-5"/>
                      <joint name="finger_a" axis="1 0 0"/>
                      <geom type="box" size="0.004 0.01 0.035" pos="-0.0505 0 0.11"/>
                      <geom name="pad_a" class="pad" pos="-0.0465 0 0.145"/>
                    </body>
                    <body name="finger_b" pos="0 0 0">
                      <inertial mass="0.02" pos="0.0465 0 0.12" diaginertia="1e-5 1e-5 1e-5"/>
                      <joint name="finger_b" axis="-1 0 0"/>
                      <geom type="box" size="0.004 0.01 0.035" pos="0.0505 0 0.11"/>
                      <geom name="pad_b" class="pad" pos="0.0465 0 0.145"/>
                    </body>
                  </body>
                </body>
              </body>
            </body>
          </body>
        </body>
      </body>
    </body>
  </worldbody>

  <actuator>
    <motor name="shoulder_pan" joint="shoulder_pan" class="ur5e"/>
    <motor name="shoulder_lift" joint="shoulder_lift" class="ur5e"/>
    <motor name="elbow" joint="elbow" class="ur5e"/>
    <motor name="wrist_1" joint="wrist_1" class="size1"/>
    <motor name="wrist_2" joint="wrist_2" class="size1"/>
    <motor name="wrist_3" joint="wrist_3" class="size1"/>
    <position name="finger_a" joint="finger_a" class="gripper"/>
    <position name="finger_b" joint="finger_b" class="gripper"/>
  </actuator>
</mujoco>
