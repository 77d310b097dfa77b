<?xml version="1.0"?>
<!-- Universal Robots UR5 kinematics for iiir (no meshes, no dynamics).
     Dimensions and limits as in the UR5 description used by pytorch-kinematics'
     tests (MIT), after Universal Robots' published DH parameters (d1 = 0.089159,
     a2 = 0.425, a3 = 0.39225, d4 = 0.10915, d5 = 0.09465, d6 = 0.0823 m).
     tool0 is the ROS-Industrial flange frame: Z out of the flange. -->
<robot name="ur5">
  <link name="base_link"/>
  <link name="shoulder_link"/>
  <link name="upper_arm_link"/>
  <link name="forearm_link"/>
  <link name="wrist_1_link"/>
  <link name="wrist_2_link"/>
  <link name="wrist_3_link"/>
  <link name="tool0"/>
  <joint name="shoulder_pan_joint" type="revolute">
    <origin xyz="0 0 0.089159" rpy="0 0 0"/>
    <parent link="base_link"/><child link="shoulder_link"/>
    <axis xyz="0 0 1"/>
    <limit lower="-3.14159265" upper="3.14159265" velocity="3.15" effort="150"/>
  </joint>
  <joint name="shoulder_lift_joint" type="revolute">
    <origin xyz="0 0.13585 0" rpy="0 1.570796325 0"/>
    <parent link="shoulder_link"/><child link="upper_arm_link"/>
    <axis xyz="0 1 0"/>
    <limit lower="-3.14159265" upper="3.14159265" velocity="3.15" effort="150"/>
  </joint>
  <joint name="elbow_joint" type="revolute">
    <origin xyz="0 -0.1197 0.425" rpy="0 0 0"/>
    <parent link="upper_arm_link"/><child link="forearm_link"/>
    <axis xyz="0 1 0"/>
    <limit lower="-3.14159265" upper="3.14159265" velocity="3.15" effort="150"/>
  </joint>
  <joint name="wrist_1_joint" type="revolute">
    <origin xyz="0 0 0.39225" rpy="0 1.570796325 0"/>
    <parent link="forearm_link"/><child link="wrist_1_link"/>
    <axis xyz="0 1 0"/>
    <limit lower="-3.14159265" upper="3.14159265" velocity="3.2" effort="28"/>
  </joint>
  <joint name="wrist_2_joint" type="revolute">
    <origin xyz="0 0.093 0" rpy="0 0 0"/>
    <parent link="wrist_1_link"/><child link="wrist_2_link"/>
    <axis xyz="0 0 1"/>
    <limit lower="-3.14159265" upper="3.14159265" velocity="3.2" effort="28"/>
  </joint>
  <joint name="wrist_3_joint" type="revolute">
    <origin xyz="0 0 0.09465" rpy="0 0 0"/>
    <parent link="wrist_2_link"/><child link="wrist_3_link"/>
    <axis xyz="0 1 0"/>
    <limit lower="-3.14159265" upper="3.14159265" velocity="3.2" effort="28"/>
  </joint>
  <joint name="wrist_3_link-tool0_fixed_joint" type="fixed">
    <origin xyz="0 0.0823 0" rpy="-1.570796325 0 0"/>
    <parent link="wrist_3_link"/><child link="tool0"/>
  </joint>
</robot>
