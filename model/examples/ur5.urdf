<?xml version="1.0"?>
<!--
  UR-type 6-axis arm written for robocal from the published standard DH values
  of the UR5 (d1 = 89.159, a2 = -425, a3 = -392.25, d4 = 109.15, d5 = 94.65,
  d6 = 82.3 mm; alpha1 = alpha4 = 90, alpha5 = -90 deg). Each joint origin is
  the previous DH row's Tz(d) Tx(a) Rx(alpha), so base_link is DH frame 0 and
  tool0 is DH frame 6 (the same robot as ur5_dh.csv). Units: m, rad.
  Meshes are placeholders: robocal never loads them.
-->
<robot name="ur5_example">
  <link name="base_link">
    <visual>
      <geometry><mesh filename="package://robocal_examples/meshes/base.stl"/></geometry>
    </visual>
    <inertial><mass value="4.0"/><inertia ixx="0.0044" ixy="0" ixz="0" iyy="0.0044" iyz="0" izz="0.0072"/></inertial>
  </link>
  <link name="shoulder_link">
    <visual>
      <geometry><mesh filename="package://robocal_examples/meshes/shoulder.stl"/></geometry>
    </visual>
  </link>
  <link name="upper_arm_link">
    <visual>
      <geometry><mesh filename="package://robocal_examples/meshes/upperarm.stl"/></geometry>
    </visual>
  </link>
  <link name="forearm_link"/>
  <link name="wrist_1_link"/>
  <link name="wrist_2_link"/>
  <link name="wrist_3_link"/>
  <link name="tool0"/>

  <!-- DH row 1: theta1 = q1 about z of frame 0 -->
  <joint name="shoulder_pan_joint" type="revolute">
    <parent link="base_link"/>
    <child link="shoulder_link"/>
    <origin xyz="0 0 0" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-3.141592653589793" upper="3.141592653589793" effort="150.0" velocity="3.15"/>
    <dynamics damping="0.0" friction="0.0"/>
  </joint>
  <!-- d1 = 89.159 mm, alpha1 = 90 deg -->
  <joint name="shoulder_lift_joint" type="revolute">
    <parent link="shoulder_link"/>
    <child link="upper_arm_link"/>
    <origin xyz="0 0 0.089159" rpy="1.5707963267948966 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-3.141592653589793" upper="0.0" effort="150.0" velocity="3.15"/>
  </joint>
  <!-- a2 = -425 mm -->
  <joint name="elbow_joint" type="revolute">
    <parent link="upper_arm_link"/>
    <child link="forearm_link"/>
    <origin xyz="-0.425 0 0" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-2.792526803190927" upper="2.792526803190927" effort="150.0" velocity="3.15"/>
  </joint>
  <!-- a3 = -392.25 mm -->
  <joint name="wrist_1_joint" type="revolute">
    <parent link="forearm_link"/>
    <child link="wrist_1_link"/>
    <origin xyz="-0.39225 0 0" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-3.141592653589793" upper="3.141592653589793" effort="28.0" velocity="3.2"/>
  </joint>
  <!-- d4 = 109.15 mm, alpha4 = 90 deg -->
  <joint name="wrist_2_joint" type="revolute">
    <parent link="wrist_1_link"/>
    <child link="wrist_2_link"/>
    <origin xyz="0 0 0.10915" rpy="1.5707963267948966 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-3.141592653589793" upper="3.141592653589793" effort="28.0" velocity="3.2"/>
  </joint>
  <!-- d5 = 94.65 mm, alpha5 = -90 deg; wrist 3 turns without stops -->
  <joint name="wrist_3_joint" type="continuous">
    <parent link="wrist_2_link"/>
    <child link="wrist_3_link"/>
    <origin xyz="0 0 0.09465" rpy="-1.5707963267948966 0 0"/>
    <axis xyz="0 0 1"/>
  </joint>
  <!-- d6 = 82.3 mm: the flange frame (DH frame 6) -->
  <joint name="flange_fixed_joint" type="fixed">
    <parent link="wrist_3_link"/>
    <child link="tool0"/>
    <origin xyz="0 0 0.0823" rpy="0 0 0"/>
  </joint>

  <transmission name="shoulder_pan_trans">
    <type>transmission_interface/SimpleTransmission</type>
    <joint name="shoulder_pan_joint"><hardwareInterface>hardware_interface/PositionJointInterface</hardwareInterface></joint>
  </transmission>
  <gazebo reference="tool0"><selfCollide>false</selfCollide></gazebo>
</robot>
