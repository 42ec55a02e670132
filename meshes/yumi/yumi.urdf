<?xml version="1.0"?>
<!--
  pliant's robot description of the ABB YuMi IRB 14000 (dual arm, 2 x 7 revolute joints,
  two servo grippers). Plain URDF: no xacro, no mesh files, no inertials.

  Provenance. Written for pliant by hand from the published kinematic facts collected in
  pliant's fact sheet (shared/yumi_facts.md). The kinematic numbers (arm mounts, joint
  origins, joint limits, velocity limits, flange and finger offsets) are those of the
  Orebro University description "OrebroUniversity/yumi", yumi_description (R. Krug,
  T. Stoyanov, AASS, Orebro University; BSD 2-clause), as reported in that fact sheet;
  the limits agree with the controller bounds of a real YuMi quoted in
  ros-industrial/abb_robot_driver issue #15, and the frame conventions follow ORU. No
  URDF or mesh file from ORU, ABB or anyone else was copied. The visual shapes (boxes
  and cylinders sized from the bounding boxes of ORU's coarse collision meshes) and the
  collision spheres (yumi_collision_spheres.txt) are pliant's own. See README.md.

  Units: metres, radians, seconds. origin rpy = fixed-axis roll-pitch-yaw of the child
  frame in the parent frame; every arm joint turns about z of its own (child) frame.
  Not in the ORU description: ORU's empty yumi_base_link (world -> yumi_body directly),
  the grasp frames, and finger joints (ORU: two prismatic joints per hand; here FIXED at
  an opening of 30 mm, so that the model has exactly 14 movable joints).
  Effort limits (300) are placeholders: no public source gives YuMi joint torques.
  Damping 0.5 is ORU's value (not identified data).

  Frames:
    world            the surface the robot stands on (underside of the body at z = 0)
    yumi_body        world + (0, 0, 0.1); ORU's body frame, the frame of the arm mounts
    gripper_x_grasp  gripper_x_base + (0, 0, 0.120): the point midway between the
                     finger pads, 16 mm inside the fingertips, where the centre of a
                     2 cm long gripped region sits; z = approach direction,
                     x = finger closing direction (x = l, r)

  Joint order (pliant's joint vector, 14 entries: left 1..7, then right 1..7, CHAIN order):
    chain   joint name        child link      ABB axis   EGM field          RAPID jointtarget
      1     yumi_joint_1_x    yumi_link_1_x      1       joints[0]          robax.rax_1
      2     yumi_joint_2_x    yumi_link_2_x      2       joints[1]          robax.rax_2
      3     yumi_joint_7_x    yumi_link_3_x      7       externalJoints[0]  extax.eax_a
      4     yumi_joint_3_x    yumi_link_4_x      3       joints[2]          robax.rax_3
      5     yumi_joint_4_x    yumi_link_5_x      4       joints[3]          robax.rax_4
      6     yumi_joint_5_x    yumi_link_6_x      5       joints[4]          robax.rax_5
      7     yumi_joint_6_x    yumi_link_7_x      6       joints[5]          robax.rax_6
  i.e. chain [1,2,3,4,5,6,7] = ABB axes [1,2,7,3,4,5,6]; the joint NAMES follow ORU and
  carry the ABB axis number (yumi_joint_N_x = ABB axis N). EGM: joints[0..5] = ABB axes
  1..6, externalJoints[0] = ABB axis 7; the controller speaks degrees, this file radians.
  Each arm is its own mechanical unit (ROB_L, ROB_R) with its own EGM channel.
  Note: abb_robot_driver's names yumi_robX_joint_1..7 are in CHAIN order, so its
  "joint_7" is ABB axis 6, not yumi_joint_7_x.

  ABB sync/home pose (chain order, degrees): left [0, -130, 135, 30, 0, 40, 0],
  right [0, -130, -135, 30, 0, 40, 0]. The all-zero configuration is in self-collision
  (both flanges meet at the centre line); do not use it as a start state.
-->
<robot name="yumi">

  <material name="pliant_light_grey"><color rgba="0.82 0.82 0.84 1"/></material>
  <material name="pliant_dark_grey"><color rgba="0.38 0.39 0.42 1"/></material>
  <material name="pliant_finger_grey"><color rgba="0.22 0.22 0.24 1"/></material>

  <!-- Root frame. Its x-y plane is the surface the robot stands on. -->
  <link name="world"/>
  <!-- Body. Origin = ORU yumi_body frame, 0.1 m above the underside. -->
  <link name="yumi_body">
    <visual>  <!-- base plate, rear -->
      <origin xyz="-0.20035 0 -0.06" rpy="0 0 0"/>
      <geometry><box size="0.3207 0.3994 0.08"/></geometry>
      <material name="pliant_light_grey"/>
    </visual>
    <visual>  <!-- left front foot -->
      <origin xyz="0.04745 0.14485 -0.075" rpy="0 0 0"/>
      <geometry><box size="0.1749 0.1097 0.05"/></geometry>
      <material name="pliant_light_grey"/>
    </visual>
    <visual>  <!-- right front foot -->
      <origin xyz="0.04745 -0.14485 -0.075" rpy="0 0 0"/>
      <geometry><box size="0.1749 0.1097 0.05"/></geometry>
      <material name="pliant_light_grey"/>
    </visual>
    <visual>  <!-- torso tower -->
      <origin xyz="-0.21035 0 0.15" rpy="0 0 0"/>
      <geometry><box size="0.3007 0.25 0.34"/></geometry>
      <material name="pliant_light_grey"/>
    </visual>
    <visual>  <!-- shoulder block -->
      <origin xyz="-0.095 0 0.38545" rpy="0 0 0"/>
      <geometry><box size="0.25 0.25 0.1709"/></geometry>
      <material name="pliant_light_grey"/>
    </visual>
  </link>
  <joint name="world_to_body" type="fixed">
    <parent link="world"/>
    <child link="yumi_body"/>
    <origin xyz="0 0 0.1" rpy="0 0 0"/>
  </joint>

  <!-- ================= LEFT ARM (mechanical unit ROB_L) ================= -->

  <link name="yumi_link_1_l">
    <visual>  <!-- axis-1 housing -->
      <origin xyz="0.0087 -0.0078 0.05" rpy="0 0 0"/>
      <geometry><cylinder radius="0.065" length="0.1"/></geometry>
      <material name="pliant_light_grey"/>
    </visual>
    <visual>  <!-- axis-2 housing -->
      <origin xyz="0.03 -0.0078 0.1" rpy="1.5707963267948966 0 0"/>
      <geometry><cylinder radius="0.049" length="0.14"/></geometry>
      <material name="pliant_dark_grey"/>
    </visual>
  </link>
  <!-- chain joint 1 of 7 = ABB axis 1 -->
  <joint name="yumi_joint_1_l" type="revolute">
    <parent link="yumi_body"/>
    <child link="yumi_link_1_l"/>
    <origin xyz="0.05355 0.0725 0.41492" rpy="0.9781 -0.5716 2.318"/>
    <axis xyz="0 0 1"/>
    <limit lower="-2.9408797896104453" upper="2.9408797896104453" velocity="3.141592653589793" effort="300"/>  <!-- -168.5 / 168.5 deg, 180 deg/s; effort: placeholder -->
    <dynamics damping="0.5"/>
  </joint>

  <link name="yumi_link_2_l">
    <visual>  <!-- axis-2 housing -->
      <origin xyz="0 0 -0.0122" rpy="0 0 0"/>
      <geometry><cylinder radius="0.048" length="0.13"/></geometry>
      <material name="pliant_dark_grey"/>
    </visual>
    <visual>  <!-- upper arm, inner part -->
      <origin xyz="-0.03 0.0864 0" rpy="1.5707963267948966 0 0"/>
      <geometry><cylinder radius="0.05" length="0.1728"/></geometry>
      <material name="pliant_light_grey"/>
    </visual>
  </link>
  <!-- chain joint 2 of 7 = ABB axis 2 -->
  <joint name="yumi_joint_2_l" type="revolute">
    <parent link="yumi_link_1_l"/>
    <child link="yumi_link_2_l"/>
    <origin xyz="0.03 0 0.1" rpy="1.5707963267948966 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-2.504547476611863" upper="0.7592182246175333" velocity="3.141592653589793" effort="300"/>  <!-- -143.5 / 43.5 deg, 180 deg/s; effort: placeholder -->
    <dynamics damping="0.5"/>
  </joint>

  <link name="yumi_link_3_l">
    <visual>  <!-- upper arm, outer part -->
      <origin xyz="0 0 0.04" rpy="0 0 0"/>
      <geometry><cylinder radius="0.047" length="0.08"/></geometry>
      <material name="pliant_light_grey"/>
    </visual>
    <visual>  <!-- elbow housing -->
      <origin xyz="-0.04188 -0.0158 0.07873" rpy="1.5707963267948966 0 0"/>
      <geometry><cylinder radius="0.048" length="0.127"/></geometry>
      <material name="pliant_dark_grey"/>
    </visual>
  </link>
  <!-- chain joint 3 of 7 = ABB axis 7 -->
  <joint name="yumi_joint_7_l" type="revolute">
    <parent link="yumi_link_2_l"/>
    <child link="yumi_link_3_l"/>
    <origin xyz="-0.03 0.17283 0" rpy="-1.5707963267948966 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-2.9408797896104453" upper="2.9408797896104453" velocity="3.141592653589793" effort="300"/>  <!-- -168.5 / 168.5 deg, 180 deg/s; effort: placeholder -->
    <dynamics damping="0.5"/>
  </joint>

  <link name="yumi_link_4_l">
    <visual>  <!-- elbow housing -->
      <origin xyz="0 0 -0.0153" rpy="0 0 0"/>
      <geometry><cylinder radius="0.048" length="0.126"/></geometry>
      <material name="pliant_dark_grey"/>
    </visual>
    <visual>  <!-- forearm, inner part -->
      <origin xyz="0.0405 0.0823 0" rpy="1.5707963267948966 0 0"/>
      <geometry><cylinder radius="0.045" length="0.1646"/></geometry>
      <material name="pliant_light_grey"/>
    </visual>
  </link>
  <!-- chain joint 4 of 7 = ABB axis 3 -->
  <joint name="yumi_joint_3_l" type="revolute">
    <parent link="yumi_link_3_l"/>
    <child link="yumi_link_4_l"/>
    <origin xyz="-0.04188 0 0.07873" rpy="1.5707963267948966 -1.5707963267948966 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-2.155481626212997" upper="1.3962634015954636" velocity="3.141592653589793" effort="300"/>  <!-- -123.5 / 80 deg, 180 deg/s; effort: placeholder -->
    <dynamics damping="0.5"/>
  </joint>

  <link name="yumi_link_5_l">
    <visual>  <!-- forearm, outer part (the axis-5 housing is drawn on link_6) -->
      <origin xyz="0 0 0.04" rpy="0 0 0"/>
      <geometry><cylinder radius="0.0415" length="0.08"/></geometry>
      <material name="pliant_light_grey"/>
    </visual>
  </link>
  <!-- chain joint 5 of 7 = ABB axis 4 -->
  <joint name="yumi_joint_4_l" type="revolute">
    <parent link="yumi_link_4_l"/>
    <child link="yumi_link_5_l"/>
    <origin xyz="0.0405 0.16461 0" rpy="-1.5707963267948966 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-5.061454830783556" upper="5.061454830783556" velocity="6.981317007977318" effort="300"/>  <!-- -290 / 290 deg, 400 deg/s; effort: placeholder -->
    <dynamics damping="0.5"/>
  </joint>

  <link name="yumi_link_6_l">
    <visual>  <!-- whole axis-5 housing, both halves (round about axis 5, so it looks the same on link_5 or link_6) -->
      <origin xyz="0 0 0.00185" rpy="0 0 0"/>
      <geometry><cylinder radius="0.0335" length="0.1371"/></geometry>
      <material name="pliant_dark_grey"/>
    </visual>
    <visual>  <!-- wrist knuckle around axis 6, up to the gripper -->
      <origin xyz="0.027 0.0005 0" rpy="1.5707963267948966 0 0"/>
      <geometry><cylinder radius="0.035" length="0.071"/></geometry>
      <material name="pliant_light_grey"/>
    </visual>
  </link>
  <!-- chain joint 6 of 7 = ABB axis 5 -->
  <joint name="yumi_joint_5_l" type="revolute">
    <parent link="yumi_link_5_l"/>
    <child link="yumi_link_6_l"/>
    <origin xyz="-0.027 0 0.10039" rpy="1.5707963267948966 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-1.53588974175501" upper="2.4085543677521746" velocity="6.981317007977318" effort="300"/>  <!-- -88 / 138 deg, 400 deg/s; effort: placeholder -->
    <dynamics damping="0.5"/>
  </joint>

  <link name="yumi_link_7_l">
    <visual>  <!-- flange -->
      <origin xyz="0 0 0.00075" rpy="0 0 0"/>
      <geometry><cylinder radius="0.0315" length="0.0235"/></geometry>
      <material name="pliant_dark_grey"/>
    </visual>
  </link>
  <!-- chain joint 7 of 7 = ABB axis 6 -->
  <joint name="yumi_joint_6_l" type="revolute">
    <parent link="yumi_link_6_l"/>
    <child link="yumi_link_7_l"/>
    <origin xyz="0.027 0.029 0" rpy="-1.5707963267948966 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-3.9968039870670147" upper="3.9968039870670147" velocity="6.981317007977318" effort="300"/>  <!-- -229 / 229 deg, 400 deg/s; effort: placeholder -->
    <dynamics damping="0.5"/>
  </joint>

  <!-- Servo gripper body; z along the approach direction, x along the finger travel. -->
  <link name="gripper_l_base">
    <visual>  <!-- gripper body -->
      <origin xyz="0 0 0.04655" rpy="0 0 0"/>
      <geometry><box size="0.0832 0.069 0.0931"/></geometry>
      <material name="pliant_dark_grey"/>
    </visual>
  </link>
  <joint name="yumi_link_7_l_to_gripper" type="fixed">
    <parent link="yumi_link_7_l"/>
    <child link="gripper_l_base"/>
    <origin xyz="0 0 0.007" rpy="0 0 3.141592653589793"/>
  </joint>

  <!-- Fingers: FIXED here, held open so that their inner faces are 15 mm from the centre (a 30 mm bar). Finger frames as in ORU (on the inner face); ORU's prismatic origin moved 0.015 m along its travel axis. -->
  <link name="gripper_l_finger_r">
    <visual>  <!-- finger -->
      <origin xyz="-0.00545 0.0061 0.0261" rpy="0 0 0"/>
      <geometry><box size="0.0109 0.0212 0.0522"/></geometry>
      <material name="pliant_finger_grey"/>
    </visual>
  </link>
  <joint name="gripper_l_base_to_finger_r" type="fixed">
    <parent link="gripper_l_base"/>
    <child link="gripper_l_finger_r"/>
    <origin xyz="-0.015 -0.0065 0.0837" rpy="0 0 0"/>
  </joint>
  <link name="gripper_l_finger_l">
    <visual>  <!-- finger -->
      <origin xyz="-0.00545 0.0061 0.0261" rpy="0 0 0"/>
      <geometry><box size="0.0109 0.0212 0.0522"/></geometry>
      <material name="pliant_finger_grey"/>
    </visual>
  </link>
  <joint name="gripper_l_base_to_finger_l" type="fixed">
    <parent link="gripper_l_base"/>
    <child link="gripper_l_finger_l"/>
    <origin xyz="0.015 0.0065 0.0837" rpy="0 0 3.141592653589793"/>
  </joint>

  <!-- Grasp frame: midway between the fingertip pads, where the object is held. z = approach direction, x = finger closing direction. -->
  <link name="gripper_l_grasp"/>
  <joint name="gripper_l_grasp_joint" type="fixed">
    <parent link="gripper_l_base"/>
    <child link="gripper_l_grasp"/>
    <origin xyz="0 0 0.12" rpy="0 0 0"/>
  </joint>

  <!-- ================= RIGHT ARM (mechanical unit ROB_R) ================= -->

  <link name="yumi_link_1_r">
    <visual>  <!-- axis-1 housing -->
      <origin xyz="0.0087 -0.0078 0.05" rpy="0 0 0"/>
      <geometry><cylinder radius="0.065" length="0.1"/></geometry>
      <material name="pliant_light_grey"/>
    </visual>
    <visual>  <!-- axis-2 housing -->
      <origin xyz="0.03 -0.0078 0.1" rpy="1.5707963267948966 0 0"/>
      <geometry><cylinder radius="0.049" length="0.14"/></geometry>
      <material name="pliant_dark_grey"/>
    </visual>
  </link>
  <!-- chain joint 1 of 7 = ABB axis 1 -->
  <joint name="yumi_joint_1_r" type="revolute">
    <parent link="yumi_body"/>
    <child link="yumi_link_1_r"/>
    <origin xyz="0.05355 -0.0725 0.41492" rpy="-0.9795 -0.5682 -2.3155"/>
    <axis xyz="0 0 1"/>
    <limit lower="-2.9408797896104453" upper="2.9408797896104453" velocity="3.141592653589793" effort="300"/>  <!-- -168.5 / 168.5 deg, 180 deg/s; effort: placeholder -->
    <dynamics damping="0.5"/>
  </joint>

  <link name="yumi_link_2_r">
    <visual>  <!-- axis-2 housing -->
      <origin xyz="0 0 -0.0122" rpy="0 0 0"/>
      <geometry><cylinder radius="0.048" length="0.13"/></geometry>
      <material name="pliant_dark_grey"/>
    </visual>
    <visual>  <!-- upper arm, inner part -->
      <origin xyz="-0.03 0.0864 0" rpy="1.5707963267948966 0 0"/>
      <geometry><cylinder radius="0.05" length="0.1728"/></geometry>
      <material name="pliant_light_grey"/>
    </visual>
  </link>
  <!-- chain joint 2 of 7 = ABB axis 2 -->
  <joint name="yumi_joint_2_r" type="revolute">
    <parent link="yumi_link_1_r"/>
    <child link="yumi_link_2_r"/>
    <origin xyz="0.03 0 0.1" rpy="1.5707963267948966 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-2.504547476611863" upper="0.7592182246175333" velocity="3.141592653589793" effort="300"/>  <!-- -143.5 / 43.5 deg, 180 deg/s; effort: placeholder -->
    <dynamics damping="0.5"/>
  </joint>

  <link name="yumi_link_3_r">
    <visual>  <!-- upper arm, outer part -->
      <origin xyz="0 0 0.04" rpy="0 0 0"/>
      <geometry><cylinder radius="0.047" length="0.08"/></geometry>
      <material name="pliant_light_grey"/>
    </visual>
    <visual>  <!-- elbow housing -->
      <origin xyz="-0.04188 -0.0158 0.07873" rpy="1.5707963267948966 0 0"/>
      <geometry><cylinder radius="0.048" length="0.127"/></geometry>
      <material name="pliant_dark_grey"/>
    </visual>
  </link>
  <!-- chain joint 3 of 7 = ABB axis 7 -->
  <joint name="yumi_joint_7_r" type="revolute">
    <parent link="yumi_link_2_r"/>
    <child link="yumi_link_3_r"/>
    <origin xyz="-0.03 0.17283 0" rpy="-1.5707963267948966 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-2.9408797896104453" upper="2.9408797896104453" velocity="3.141592653589793" effort="300"/>  <!-- -168.5 / 168.5 deg, 180 deg/s; effort: placeholder -->
    <dynamics damping="0.5"/>
  </joint>

  <link name="yumi_link_4_r">
    <visual>  <!-- elbow housing -->
      <origin xyz="0 0 -0.0153" rpy="0 0 0"/>
      <geometry><cylinder radius="0.048" length="0.126"/></geometry>
      <material name="pliant_dark_grey"/>
    </visual>
    <visual>  <!-- forearm, inner part -->
      <origin xyz="0.0405 0.0823 0" rpy="1.5707963267948966 0 0"/>
      <geometry><cylinder radius="0.045" length="0.1646"/></geometry>
      <material name="pliant_light_grey"/>
    </visual>
  </link>
  <!-- chain joint 4 of 7 = ABB axis 3 -->
  <joint name="yumi_joint_3_r" type="revolute">
    <parent link="yumi_link_3_r"/>
    <child link="yumi_link_4_r"/>
    <origin xyz="-0.04188 0 0.07873" rpy="1.5707963267948966 -1.5707963267948966 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-2.155481626212997" upper="1.3962634015954636" velocity="3.141592653589793" effort="300"/>  <!-- -123.5 / 80 deg, 180 deg/s; effort: placeholder -->
    <dynamics damping="0.5"/>
  </joint>

  <link name="yumi_link_5_r">
    <visual>  <!-- forearm, outer part (the axis-5 housing is drawn on link_6) -->
      <origin xyz="0 0 0.04" rpy="0 0 0"/>
      <geometry><cylinder radius="0.0415" length="0.08"/></geometry>
      <material name="pliant_light_grey"/>
    </visual>
  </link>
  <!-- chain joint 5 of 7 = ABB axis 4 -->
  <joint name="yumi_joint_4_r" type="revolute">
    <parent link="yumi_link_4_r"/>
    <child link="yumi_link_5_r"/>
    <origin xyz="0.0405 0.16461 0" rpy="-1.5707963267948966 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-5.061454830783556" upper="5.061454830783556" velocity="6.981317007977318" effort="300"/>  <!-- -290 / 290 deg, 400 deg/s; effort: placeholder -->
    <dynamics damping="0.5"/>
  </joint>

  <link name="yumi_link_6_r">
    <visual>  <!-- whole axis-5 housing, both halves (round about axis 5, so it looks the same on link_5 or link_6) -->
      <origin xyz="0 0 0.00185" rpy="0 0 0"/>
      <geometry><cylinder radius="0.0335" length="0.1371"/></geometry>
      <material name="pliant_dark_grey"/>
    </visual>
    <visual>  <!-- wrist knuckle around axis 6, up to the gripper -->
      <origin xyz="0.027 0.0005 0" rpy="1.5707963267948966 0 0"/>
      <geometry><cylinder radius="0.035" length="0.071"/></geometry>
      <material name="pliant_light_grey"/>
    </visual>
  </link>
  <!-- chain joint 6 of 7 = ABB axis 5 -->
  <joint name="yumi_joint_5_r" type="revolute">
    <parent link="yumi_link_5_r"/>
    <child link="yumi_link_6_r"/>
    <origin xyz="-0.027 0 0.10039" rpy="1.5707963267948966 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-1.53588974175501" upper="2.4085543677521746" velocity="6.981317007977318" effort="300"/>  <!-- -88 / 138 deg, 400 deg/s; effort: placeholder -->
    <dynamics damping="0.5"/>
  </joint>

  <link name="yumi_link_7_r">
    <visual>  <!-- flange -->
      <origin xyz="0 0 0.00075" rpy="0 0 0"/>
      <geometry><cylinder radius="0.0315" length="0.0235"/></geometry>
      <material name="pliant_dark_grey"/>
    </visual>
  </link>
  <!-- chain joint 7 of 7 = ABB axis 6 -->
  <joint name="yumi_joint_6_r" type="revolute">
    <parent link="yumi_link_6_r"/>
    <child link="yumi_link_7_r"/>
    <origin xyz="0.027 0.029 0" rpy="-1.5707963267948966 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-3.9968039870670147" upper="3.9968039870670147" velocity="6.981317007977318" effort="300"/>  <!-- -229 / 229 deg, 400 deg/s; effort: placeholder -->
    <dynamics damping="0.5"/>
  </joint>

  <!-- Servo gripper body; z along the approach direction, x along the finger travel. -->
  <link name="gripper_r_base">
    <visual>  <!-- gripper body -->
      <origin xyz="0 0 0.04655" rpy="0 0 0"/>
      <geometry><box size="0.0832 0.069 0.0931"/></geometry>
      <material name="pliant_dark_grey"/>
    </visual>
  </link>
  <joint name="yumi_link_7_r_to_gripper" type="fixed">
    <parent link="yumi_link_7_r"/>
    <child link="gripper_r_base"/>
    <origin xyz="0 0 0.007" rpy="0 0 3.141592653589793"/>
  </joint>

  <!-- Fingers: FIXED here, held open so that their inner faces are 15 mm from the centre (a 30 mm bar). Finger frames as in ORU (on the inner face); ORU's prismatic origin moved 0.015 m along its travel axis. -->
  <link name="gripper_r_finger_r">
    <visual>  <!-- finger -->
      <origin xyz="-0.00545 0.0061 0.0261" rpy="0 0 0"/>
      <geometry><box size="0.0109 0.0212 0.0522"/></geometry>
      <material name="pliant_finger_grey"/>
    </visual>
  </link>
  <joint name="gripper_r_base_to_finger_r" type="fixed">
    <parent link="gripper_r_base"/>
    <child link="gripper_r_finger_r"/>
    <origin xyz="-0.015 -0.0065 0.0837" rpy="0 0 0"/>
  </joint>
  <link name="gripper_r_finger_l">
    <visual>  <!-- finger -->
      <origin xyz="-0.00545 0.0061 0.0261" rpy="0 0 0"/>
      <geometry><box size="0.0109 0.0212 0.0522"/></geometry>
      <material name="pliant_finger_grey"/>
    </visual>
  </link>
  <joint name="gripper_r_base_to_finger_l" type="fixed">
    <parent link="gripper_r_base"/>
    <child link="gripper_r_finger_l"/>
    <origin xyz="0.015 0.0065 0.0837" rpy="0 0 3.141592653589793"/>
  </joint>

  <!-- Grasp frame: midway between the fingertip pads, where the object is held. z = approach direction, x = finger closing direction. -->
  <link name="gripper_r_grasp"/>
  <joint name="gripper_r_grasp_joint" type="fixed">
    <parent link="gripper_r_base"/>
    <child link="gripper_r_grasp"/>
    <origin xyz="0 0 0.12" rpy="0 0 0"/>
  </joint>

</robot>
