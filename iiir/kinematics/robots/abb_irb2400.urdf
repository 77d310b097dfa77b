<?xml version="1.0"?>
<!-- ABB IRB 2400 kinematics for iiir (no meshes, no dynamics).
     Dimensions, joint limits and joint speeds as published by ROS-Industrial's
     abb_irb2400_support package (Apache-2.0): joint origins in metres, angles in
     radians, velocities in rad/s. iiir converts lengths to mm where it reads them.
     tool0 is the ROS-Industrial flange frame: Z out of the flange. -->
<robot name="abb_irb2400">
  <link name="base_link"/>
  <link name="link_1"/>
  <link name="link_2"/>
  <link name="link_3"/>
  <link name="link_4"/>
  <link name="link_5"/>
  <link name="link_6"/>
  <link name="tool0"/>
  <joint name="joint_1" type="revolute">
    <origin xyz="0 0 0" rpy="0 0 0"/>
    <parent link="base_link"/><child link="link_1"/>
    <axis xyz="0 0 1"/>
    <limit lower="-3.1416" upper="3.1416" velocity="2.618" effort="0"/>
  </joint>
  <joint name="joint_2" type="revolute">
    <origin xyz="0.1 0 0.615" rpy="0 0 0"/>
    <parent link="link_1"/><child link="link_2"/>
    <axis xyz="0 1 0"/>
    <limit lower="-1.7453" upper="1.9199" velocity="2.618" effort="0"/>
  </joint>
  <joint name="joint_3" type="revolute">
    <origin xyz="0 0 0.705" rpy="0 0 0"/>
    <parent link="link_2"/><child link="link_3"/>
    <axis xyz="0 1 0"/>
    <limit lower="-1.0472" upper="1.1345" velocity="2.618" effort="0"/>
  </joint>
  <joint name="joint_4" type="revolute">
    <origin xyz="0.258 0 0.135" rpy="0 0 0"/>
    <parent link="link_3"/><child link="link_4"/>
    <axis xyz="1 0 0"/>
    <limit lower="-3.49" upper="3.49" velocity="6.2832" effort="0"/>
  </joint>
  <joint name="joint_5" type="revolute">
    <origin xyz="0.497 0 0" rpy="0 0 0"/>
    <parent link="link_4"/><child link="link_5"/>
    <axis xyz="0 1 0"/>
    <limit lower="-2.0944" upper="2.0944" velocity="6.2832" effort="0"/>
  </joint>
  <joint name="joint_6" type="revolute">
    <origin xyz="0.085 0 0" rpy="0 0 0"/>
    <parent link="link_5"/><child link="link_6"/>
    <axis xyz="1 0 0"/>
    <limit lower="-6.9813" upper="6.9813" velocity="7.854" effort="0"/>
  </joint>
  <joint name="joint_6-tool0" type="fixed">
    <origin xyz="0 0 0" rpy="0 1.57079632679 0"/>
    <parent link="link_6"/><child link="tool0"/>
  </joint>
</robot>
