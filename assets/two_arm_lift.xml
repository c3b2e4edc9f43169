<!--
  Two UR5e arms lifting a pot: the scene of the paper's section IV (robosuite 1.5 "TwoArmLift",
  env_configuration "opposed", which the paper calls 'single'), rebuilt for qvec-arms.

  Geometry and masses follow robosuite's TwoArmLift (see shared/notes/robosuite-twoarmlift.md):
  table top at z = 0.80 m (0.8 x 0.8 m), pot centre at table centre, arm bases at y = -/+0.56 m,
  z = 0.912 m, facing the pot. Agent 0 / "left" is the arm at y = -0.56, agent 1 / "right" the
  one at y = +0.56 (the paper's i = 1 and i = 2).

  Physics: 2 ms timestep; the environment runs 125 steps per 4 Hz control step.
  Contacts: only the pot's box (base and walls) vs table and floor (bit 1) and the finger pads vs
  the gripped handle bars (bit 2) are enabled, which keeps the contact set to ~12 points.
-->
<mujoco model="two_arm_lift">
  <compiler angle="radian" autolimits="true"/>
  <!-- Newton solver at MuJoCo's defaults (iterations 100, ls_iterations 50). It converges in
       under 10 iterations here, but its line search needs up to ~28 evaluations while the pot is
       squeezed between four pads: a cap of 10 line-search iterations (an earlier setting, for
       speed) cut 14 % of the solves short, and the unconverged contact forces launched the pot
       metres up (docs/scene.md, "Physics: causes and fixes"). The defaults cost no measurable
       time: the solve ends at the tolerance long before the caps. -->
  <option timestep="0.002" iterations="100" ls_iterations="50" integrator="implicitfast"
          cone="elliptic" impratio="10"/>

  <asset>
    <model name="arm" file="ur5e_2f85.xml"/>
    <texture name="grid" type="2d" builtin="checker" width="256" height="256"
             rgb1="0.3 0.33 0.36" rgb2="0.25 0.28 0.31"/>
    <material name="floor" texture="grid" texrepeat="8 8"/>
  </asset>

  <visual>
    <headlight ambient="0.4 0.4 0.4" diffuse="0.6 0.6 0.6"/>
    <global offwidth="1280" offheight="960"/>
  </visual>

  <default>
    <default class="pot">
      <!-- Mass 1.20 kg in all, as robosuite's pot (1.21 kg). Its walls rise 0.14 m above the
           base, ours 0.13 m so that the rim is at 0.14 m overall; density 1075 kg/m^3 instead
           of 1000 restores the mass. -->
      <geom type="box" density="1075" contype="0" conaffinity="0" rgba="0.75 0.45 0.2 1"
            friction="1 0.005 0.0001"/>
      <default class="handle">
        <!-- The gripped bar of each loop, 20 x 20 mm. Box-box contact gives the pads a stable
             4-point face contact (a capsule bar popped out of the grip when the pads met it
             slightly tilted). -->
        <geom type="box" size="0.055 0.01 0.01" contype="0" conaffinity="2" condim="3"
              solref="0.004 1" solimp="0.95 0.99 0.001" rgba="0.3 0.5 0.8 1"/>
      </default>
    </default>
  </default>

  <worldbody>
    <light pos="0 0 3" dir="0 0 -1" directional="true"/>
    <!-- Cameras draw only (no sensor reads them): the physics is the same with any. front: facing
         the arms from 2.1 m, as the paper's Figures 2-3 (the left arm on the left of the image);
         close: the pot and both grippers from 0.78 m in front, aimed at z = 0.98 m, so that
         the image spans the table top to 0.25 m above the handles (a full lift) and both
         wrists (the left arm on the left); side: from the left front corner, shows the tilt. -->
    <camera name="front" pos="2.1 0 1.75" xyaxes="0 1 0 -0.45 0 1"/>
    <camera name="close" pos="1.0 0 1.22" xyaxes="0 1 0 -0.25 0 1"/>
    <camera name="side" pos="1.1 -1.3 1.4" xyaxes="0.76 0.65 0 -0.3 0.35 1"/>
    <!-- The floor and the pot walls collide too (bit 1), so that a dropped pot lands somewhere
         instead of falling through the world; they cost nothing while the pot is held. -->
    <geom name="floor" type="plane" size="3 3 0.1" material="floor" contype="1" conaffinity="0"/>

    <!-- Table: top at 0.80 m; only its top (a 0.05 m slab) collides, with the pot base. -->
    <body name="table">
      <geom name="table_top" type="box" size="0.4 0.4 0.025" pos="0 0 0.775" contype="1"
            conaffinity="0" friction="1 0.005 0.0001" rgba="0.55 0.4 0.3 1"/>
      <geom type="cylinder" size="0.025 0.375" pos="0.35 0.35 0.375" contype="0" conaffinity="0"/>
      <geom type="cylinder" size="0.025 0.375" pos="-0.35 0.35 0.375" contype="0" conaffinity="0"/>
      <geom type="cylinder" size="0.025 0.375" pos="0.35 -0.35 0.375" contype="0" conaffinity="0"/>
      <geom type="cylinder" size="0.025 0.375" pos="-0.35 -0.35 0.375" contype="0" conaffinity="0"/>
    </body>

    <!-- Pot: open box 0.14 m, walls 0.01 m; rests with its centre 0.07 m above the table. -->
    <body name="pot" pos="0 0 0.87" childclass="pot">
      <freejoint name="pot"/>
      <geom name="pot_base" size="0.07 0.07 0.005" pos="0 0 -0.065" conaffinity="1"/>
      <geom size="0.07 0.005 0.065" pos="0 0.065 0.005" conaffinity="1"/>
      <geom size="0.07 0.005 0.065" pos="0 -0.065 0.005" conaffinity="1"/>
      <geom size="0.005 0.06 0.065" pos="0.065 0 0.005" conaffinity="1"/>
      <geom size="0.005 0.06 0.065" pos="-0.065 0 0.005" conaffinity="1"/>
      <!-- Handle loops: centre bar at 0.16 m (0.11 m long), side bars at x = +-0.045 from
           y = 0.07 to 0.17, top level with the rim. -->
      <geom name="handle_left" class="handle" pos="0 -0.16 0.06"/>
      <geom size="0.01 0.05 0.01" pos="0.045 -0.12 0.06"/>
      <geom size="0.01 0.05 0.01" pos="-0.045 -0.12 0.06"/>
      <geom name="handle_right" class="handle" pos="0 0.16 0.06"/>
      <geom size="0.01 0.05 0.01" pos="0.045 0.12 0.06"/>
      <geom size="0.01 0.05 0.01" pos="-0.045 0.12 0.06"/>
      <!-- Reward target points on the handles (robosuite's handle sites). -->
      <site name="handle_left" pos="0 -0.155 0.06" size="0.006" rgba="0 1 0 0.6"/>
      <site name="handle_right" pos="0 0.155 0.06" size="0.006" rgba="0 1 0 0.6"/>
    </body>

    <body name="left_mount" pos="0 -0.56 0.912" euler="0 0 1.5707963267949">
      <attach model="arm" body="base" prefix="left_"/>
    </body>
    <body name="right_mount" pos="0 0.56 0.912" euler="0 0 -1.5707963267949">
      <attach model="arm" body="base" prefix="right_"/>
    </body>
  </worldbody>

  <keyframe>
    <!-- "grasp", the pose every episode starts from (before the reset noise): the pot resting on
         the table at its centre; each arm at the grasp pose, grip point on its handle bar's
         centre (0, -/+0.16, 0.93), tool axis down, fingers across the bar (solved by damped least
         squares from robosuite's default UR5e pose [-0.470, -1.735, 2.480, -2.275, -1.590,
         -1.991], which it stays close to; the right arm is the left's mirror image, same angles);
         each finger at 32.5 mm, where its pad's face meets the 20 mm bar (pad at -46.5 mm, 4 mm
         half-thick); the finger servos commanded past closed (ctrl 0.1), the arm motors at 0.
         qpos: pot (x y z, quaternion), then per arm pan, lift, elbow, wrist 1-3, finger a, b. -->
    <key name="grasp"
         qpos="0 0 0.87 1 0 0 0
               -0.34160523 -1.44427269 2.40819657 -2.53472021 -1.57079633 -1.91240156 0.0325 0.0325
               -0.34160523 -1.44427269 2.40819657 -2.53472021 -1.57079633 -1.91240156 0.0325 0.0325"
         ctrl="0 0 0 0 0 0 0.1 0.1 0 0 0 0 0 0 0.1 0.1"/>
  </keyframe>
</mujoco>
