<?xml version="1.0"?>
<!-- Yamaha YK250X SCARA kinematics for iiir (no meshes, no dynamics): the robot of Kwon et al.
     (Kwon et al., section 3). Dimensions and joint ranges as Yamaha publishes them for the YK250X
     (YK-X series catalogue): X-axis (inner) arm 100 mm, Y-axis (outer) arm 150 mm, Z stroke
     150 mm, R +/-360 deg; X-axis +/-110 deg, Y-axis +/-144 deg. Metres and radians.
     Joint speeds: see yamaha_yk250x.yaml. tool0 is the quill's end, Z up; the suction cup
     points down along -Z. -->
<robot name="yamaha_yk250x">
  <link name="base_link"/>
  <link name="link_1"/>
  <link name="link_2"/>
  <link name="link_3"/>
  <link name="tool0"/>
  <joint name="joint_1" type="revolute">
    <origin xyz="0 0 0" rpy="0 0 0"/>
    <parent link="base_link"/><child link="link_1"/>
    <axis xyz="0 0 1"/>
    <limit lower="-1.9199" upper="1.9199" velocity="16.0" effort="0"/>
  </joint>
  <joint name="joint_2" type="revolute">
    <origin xyz="0.100 0 0" rpy="0 0 0"/>
    <parent link="link_1"/><child link="link_2"/>
    <axis xyz="0 0 1"/>
    <limit lower="-2.5133" upper="2.5133" velocity="26.67" effort="0"/>
  </joint>
  <joint name="joint_3" type="prismatic">
    <origin xyz="0.150 0 0" rpy="0 0 0"/>
    <parent link="link_2"/><child link="link_3"/>
    <axis xyz="0 0 1"/>
    <limit lower="-0.150" upper="0.0" velocity="1.1" effort="0"/>
  </joint>
  <joint name="joint_4" type="revolute">
    <origin xyz="0 0 0" rpy="0 0 0"/>
    <parent link="link_3"/><child link="tool0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-6.2832" upper="6.2832" velocity="17.8" effort="0"/>
  </joint>
</robot>
