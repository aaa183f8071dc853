<!--
  PR2-like right arm, 7 DOF, primitives only.

  Kinematics, joint ranges, efforts, damping and link masses follow PR2's published description
  (pr2_common, pr2_description/urdf/shoulder, upper_arm, forearm, gripper); see models/README.md.
  The torso is fixed at a lift of 0.20 m: torso_lift_link = (-0.05, 0, 0.051 + 0.7397 + 0.20) from
  the floor under the base centre. Continuous joints (forearm_roll, wrist_roll) are given a finite
  range of +-pi so that every joint is a plain revolute (nq == nv == 7, also in pinocchio).

  Joint velocity limits (rad/s, not expressible in MJCF; use them in mink's VelocityLimit):
    shoulder_pan 2.088, shoulder_lift 2.082, upper_arm_roll 3.27, elbow_flex 3.3,
    forearm_roll 3.6, wrist_flex 3.078, wrist_roll 3.6.
  PR2's safety controller keeps the joints inside soft limits (tighter than the ranges here):
    shoulder_pan -2.1354 .. 0.5646, shoulder_lift -0.3536 .. 1.2963, upper_arm_roll -3.75 .. 0.65,
    elbow_flex -2.1213 .. -0.15, wrist_flex -2.0 .. -0.1.

  Actuators are position servos with PR2's effort limits as forcerange. They are not meant to hold
  the arm against gravity (the lift joint needs 30-45 N m, above its 30 N m limit; the real PR2 has
  a spring counterbalance): the controller adds gravity compensation through qfrc_applied.

  Contact bits: arm collision geoms have contype=2 conaffinity=1, so they never collide with each
  other (2 & 1 == 0) but do collide with static scenery (contype=1 conaffinity=1) and with button
  caps (contype=4 conaffinity=2).
-->
<mujoco model="pr2_arm">
  <compiler angle="radian" autolimits="true"/>

  <default>
    <default class="pr2">
      <joint type="hinge" damping="0.1" armature="0.01" limited="true"/>
      <position inheritrange="1"/>
      <default class="pr2_visual">
        <geom contype="0" conaffinity="0" group="2" density="0"/>
      </default>
      <default class="pr2_collision">
        <geom contype="2" conaffinity="1" group="3" density="0" condim="3" friction="0.8 0.02 0.001"
          rgba="0.3 0.6 0.3 0.4"/>
        <default class="pr2_fingertip">
          <geom type="sphere" size="0.012" condim="3" friction="1 0.02 0.001" solref="0.004 1"
            solimp="0.95 0.99 0.001"/>
        </default>
      </default>
      <default class="pr2_big">
        <joint damping="10" armature="0.05"/>
        <position kp="800" kv="40" forcerange="-30 30"/>
      </default>
      <default class="pr2_mid">
        <joint armature="0.02"/>
        <position kp="400" kv="10" forcerange="-30 30"/>
      </default>
      <default class="pr2_wrist">
        <joint armature="0.01"/>
        <position kp="100" kv="2" forcerange="-10 10"/>
      </default>
    </default>
  </default>

  <asset>
    <material name="pr2_white" rgba="0.88 0.88 0.86 1" specular="0.3" shininess="0.4"/>
    <material name="pr2_grey" rgba="0.45 0.46 0.48 1" specular="0.3" shininess="0.4"/>
    <material name="pr2_dark" rgba="0.13 0.13 0.14 1" specular="0.2" shininess="0.3"/>
    <material name="pr2_red" rgba="0.75 0.1 0.1 1" specular="0.3" shininess="0.4"/>
    <material name="pr2_finger" rgba="0.2 0.2 0.22 1" specular="0.4" shininess="0.5"/>
  </asset>

  <worldbody>
    <!-- Fixed base and torso mount (pedestal). Its frame is the floor under the base centre. -->
    <body name="base" childclass="pr2">
      <geom name="base_visual" class="pr2_visual" type="box" size="0.2 0.2 0.06" pos="0 0 0.06"
        material="pr2_grey"/>
      <geom name="pedestal_visual" class="pr2_visual" type="cylinder" size="0.09 0.3"
        pos="-0.05 0 0.42" material="pr2_white"/>
      <geom name="pedestal_collision" class="pr2_collision" type="cylinder" size="0.09 0.3"
        pos="-0.05 0 0.42"/>
      <body name="torso_lift_link" pos="-0.05 0 0.9907">
        <inertial pos="0 0 0" mass="36.449" diaginertia="1.0 1.0 0.5"/>
        <geom name="torso_visual" class="pr2_visual" type="box" size="0.1 0.1 0.27"
          pos="-0.05 0 -0.02" material="pr2_white"/>
        <geom name="torso_collision" class="pr2_collision" type="box" size="0.1 0.1 0.27"
          pos="-0.05 0 -0.02"/>
        <geom name="head_visual" class="pr2_visual" type="box" size="0.07 0.11 0.06"
          pos="0.0 0 0.38" material="pr2_dark"/>
        <geom name="head_eyes_visual" class="pr2_visual" type="cylinder" size="0.02 0.06"
          pos="0.07 0 0.38" zaxis="0 1 0" material="pr2_grey"/>
        <geom name="neck_visual" class="pr2_visual" type="cylinder" size="0.03 0.05"
          pos="-0.02 0 0.29" material="pr2_grey"/>

        <!-- joint origins, axes and ranges: pr2_common (right arm) -->
        <body name="shoulder_pan_link" pos="0 -0.188 0">
          <inertial pos="-0.001201 0.024513 -0.098231" mass="25.799322"
            diaginertia="0.866180 0.874216 0.273538"/>
          <joint name="shoulder_pan" class="pr2_big" axis="0 0 1" range="-2.2854 0.7146"/>
          <geom name="shoulder_pan_visual" class="pr2_visual" type="cylinder" size="0.085 0.13"
            pos="0 0 -0.09" material="pr2_white"/>
          <geom name="shoulder_pan_collision" class="pr2_collision" type="cylinder"
            size="0.085 0.13" pos="0 0 -0.09"/>

          <body name="shoulder_lift_link" pos="0.1 0 0">
            <inertial pos="0.02195 -0.02664 -0.03127" mass="2.74988"
              diaginertia="0.021058 0.021270 0.019753"/>
            <joint name="shoulder_lift" class="pr2_big" axis="0 1 0" range="-0.5236 1.3963"/>
            <geom name="shoulder_lift_visual" class="pr2_visual" type="cylinder" size="0.075 0.06"
              zaxis="0 1 0" material="pr2_dark"/>
            <geom name="shoulder_lift_collision" class="pr2_collision" type="cylinder"
              size="0.075 0.06" zaxis="0 1 0"/>

            <body name="upper_arm_link">
              <inertial pos="0.21398 -0.01621 -0.0002" mass="6.01769"
                diaginertia="0.015377 0.074737 0.076088"/>
              <joint name="upper_arm_roll" class="pr2_mid" axis="1 0 0" range="-3.9 0.8"/>
              <geom name="upper_arm_visual" class="pr2_visual" type="capsule" size="0.055"
                fromto="0.1 0 0 0.33 0 0" material="pr2_white"/>
              <geom name="upper_arm_roll_visual" class="pr2_visual" type="cylinder" size="0.06 0.03"
                pos="0.05 0 0" zaxis="1 0 0" material="pr2_red"/>
              <geom name="upper_arm_collision" class="pr2_collision" type="capsule" size="0.055"
                fromto="0.1 0 0 0.33 0 0"/>

              <body name="elbow_flex_link" pos="0.4 0 0">
                <inertial pos="0.01014 0.00032 -0.01211" mass="1.90327"
                  diaginertia="0.003465 0.004416 0.003592"/>
                <joint name="elbow_flex" class="pr2_mid" damping="1" axis="0 1 0"
                  range="-2.3213 0"/>
                <geom name="elbow_visual" class="pr2_visual" type="cylinder" size="0.05 0.05"
                  zaxis="0 1 0" material="pr2_dark"/>
                <geom name="elbow_collision" class="pr2_collision" type="cylinder" size="0.05 0.05"
                  zaxis="0 1 0"/>

                <body name="forearm_link">
                  <inertial pos="0.18791 -0.00017 -0.00912" mass="2.57968"
                    diaginertia="0.003649 0.015077 0.016593"/>
                  <joint name="forearm_roll" class="pr2_mid" axis="1 0 0" range="-3.14159 3.14159"/>
                  <geom name="forearm_visual" class="pr2_visual" type="capsule" size="0.045"
                    fromto="0.09 0 0 0.25 0 0" material="pr2_white"/>
                  <geom name="forearm_roll_visual" class="pr2_visual" type="cylinder"
                    size="0.048 0.02" pos="0.07 0 0" zaxis="1 0 0" material="pr2_red"/>
                  <geom name="forearm_collision" class="pr2_collision" type="capsule" size="0.045"
                    fromto="0.09 0 0 0.25 0 0"/>

                  <body name="wrist_flex_link" pos="0.321 0 0">
                    <inertial pos="-0.00157 0 -0.00075" mass="0.61402"
                      diaginertia="0.000652 0.000198 0.000645"/>
                    <joint name="wrist_flex" class="pr2_wrist" axis="0 1 0" range="-2.18 0"/>
                    <geom name="wrist_flex_visual" class="pr2_visual" type="cylinder"
                      size="0.032 0.035" zaxis="0 1 0" material="pr2_dark"/>
                    <geom name="wrist_flex_collision" class="pr2_collision" type="cylinder"
                      size="0.032 0.035" zaxis="0 1 0"/>

                    <!-- wrist roll link and gripper palm (fixed to it in pr2_common), merged -->
                    <body name="wrist_roll_link">
                      <inertial pos="0.06623 0.00053 -0.00119" mass="0.58007"
                        diaginertia="0.000352 0.000677 0.000866"/>
                      <joint name="wrist_roll" class="pr2_wrist" axis="1 0 0"
                        range="-3.14159 3.14159"/>
                      <site name="palm" pos="0 0 0" size="0.005" group="4"/>
                      <geom name="palm_visual" class="pr2_visual" type="box" size="0.045 0.04 0.028"
                        pos="0.06 0 0" material="pr2_grey"/>
                      <geom name="palm_collision" class="pr2_collision" type="box"
                        size="0.045 0.04 0.028" pos="0.06 0 0"/>

                      <!-- closed gripper: two fingers meet at the fingertip (presses buttons) -->
                      <body name="gripper" pos="0.105 0 0">
                        <inertial pos="0.04 0 0" mass="0.34" diaginertia="0.0002 0.0003 0.0003"/>
                        <geom name="finger_l_visual" class="pr2_visual" type="box"
                          size="0.035 0.006 0.012" pos="0.03 0.014 0" euler="0 0 -0.3"
                          material="pr2_finger"/>
                        <geom name="finger_r_visual" class="pr2_visual" type="box"
                          size="0.035 0.006 0.012" pos="0.03 -0.014 0" euler="0 0 0.3"
                          material="pr2_finger"/>
                        <geom name="fingertip_visual" class="pr2_visual" type="sphere" size="0.012"
                          pos="0.075 0 0" material="pr2_red"/>
                        <geom name="fingers_collision" class="pr2_collision" type="capsule"
                          size="0.016" fromto="0.0 0 0 0.05 0 0"/>
                        <geom name="fingertip_collision" class="pr2_fingertip" pos="0.075 0 0"/>
                        <!-- tool frame: 0.18 m along x from the palm, at the fingertip centre -->
                        <site name="tool" pos="0.075 0 0" size="0.006" rgba="1 0.5 0 1" group="4"/>
                      </body>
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
    <position name="shoulder_pan" joint="shoulder_pan" class="pr2_big"/>
    <position name="shoulder_lift" joint="shoulder_lift" class="pr2_big"/>
    <position name="upper_arm_roll" joint="upper_arm_roll" class="pr2_mid"/>
    <position name="elbow_flex" joint="elbow_flex" class="pr2_mid"/>
    <position name="forearm_roll" joint="forearm_roll" class="pr2_mid" kp="150"/>
    <position name="wrist_flex" joint="wrist_flex" class="pr2_wrist"/>
    <position name="wrist_roll" joint="wrist_roll" class="pr2_wrist"/>
  </actuator>

  <keyframe>
    <!-- ready pose: fingertip pointing down, 0.17 m above button_robot_C in scene.xml -->
    <key name="home" qpos="-0.45 -0.2 -1.29 -1.84 -1.3 -1.79 0"
      ctrl="-0.45 -0.2 -1.29 -1.84 -1.3 -1.79 0"/>
  </keyframe>
</mujoco>
