<?xml version="1.0"?>
<robot name="arm6">
  <link name="base_link"/>
  <joint name="joint1" type="revolute">
    <parent link="base_link"/><child link="link1"/>
    <origin xyz="0.0 0.0 0.0" rpy="0.0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-6.283185307179586" upper="6.283185307179586" effort="150" velocity="3.15"/>
  </joint>
  <link name="link1">
    <inertial>
      <origin xyz="0.0 -0.0019300000000000016 0.063549" rpy="1.5707963267948966 0 0"/>
      <mass value="3.7"/>
      <inertia ixx="0.0102" iyy="0.0101" izz="0.0067" ixy="0.0003" iyz="-0.0004" ixz="0.0002"/>
    </inertial>
  </link>
  <joint name="joint2" type="revolute">
    <parent link="link1"/><child link="link2"/>
    <origin xyz="0.0 0.0 0.089159" rpy="1.5707963267948966 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-6.283185307179586" upper="6.283185307179586" effort="150" velocity="3.15"/>
  </joint>
  <link name="link2">
    <inertial>
      <origin xyz="-0.2125 0.0 0.11336" rpy="0.0 0 0"/>
      <mass value="8.393"/>
      <inertia ixx="0.0133" iyy="0.1419" izz="0.1409" ixy="0.0011" iyz="0.0007" ixz="-0.0021"/>
    </inertial>
  </link>
  <joint name="joint3" type="revolute">
    <parent link="link2"/><child link="link3"/>
    <origin xyz="-0.425 0.0 0.0" rpy="0.0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-3.141592653589793" upper="3.141592653589793" effort="150" velocity="3.15"/>
  </joint>
  <link name="link3">
    <inertial>
      <origin xyz="-0.24225 0.0 0.0265" rpy="0.0 0 0"/>
      <mass value="2.275"/>
      <inertia ixx="0.0031" iyy="0.0424" izz="0.0421" ixy="-0.0002" iyz="0.0001" ixz="0.0009"/>
    </inertial>
  </link>
  <joint name="joint4" type="revolute">
    <parent link="link3"/><child link="link4"/>
    <origin xyz="-0.39225 0.0 0.0" rpy="0.0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-6.283185307179586" upper="6.283185307179586" effort="150" velocity="3.15"/>
  </joint>
  <link name="link4">
    <inertial>
      <origin xyz="0.0 -0.01634 0.10735" rpy="1.5707963267948966 0 0"/>
      <mass value="1.219"/>
      <inertia ixx="0.0021" iyy="0.002" izz="0.0016" ixy="0.0001" iyz="0.0" ixz="-0.0001"/>
    </inertial>
  </link>
  <joint name="joint5" type="revolute">
    <parent link="link4"/><child link="link5"/>
    <origin xyz="0.0 0.0 0.10915" rpy="1.5707963267948966 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-6.283185307179586" upper="6.283185307179586" effort="150" velocity="3.15"/>
  </joint>
  <link name="link5">
    <inertial>
      <origin xyz="0.0 0.01634 0.09285" rpy="-1.5707963267948966 0 0"/>
      <mass value="1.219"/>
      <inertia ixx="0.0021" iyy="0.002" izz="0.0016" ixy="-0.0001" iyz="0.0001" ixz="0.0"/>
    </inertial>
  </link>
  <joint name="joint6" type="revolute">
    <parent link="link5"/><child link="link6"/>
    <origin xyz="0.0 0.0 0.09465" rpy="-1.5707963267948966 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-6.283185307179586" upper="6.283185307179586" effort="150" velocity="3.15"/>
  </joint>
  <link name="link6">
    <inertial>
      <origin xyz="0.0 0.0 0.081141" rpy="0.0 0 0"/>
      <mass value="0.1879"/>
      <inertia ixx="0.0001" iyy="0.0001" izz="0.00013" ixy="0.0" iyz="0.0" ixz="0.0"/>
    </inertial>
  </link>
  <joint name="tool_joint" type="fixed">
    <parent link="link6"/><child link="tool0"/>
    <origin xyz="0.0 0.0 0.0823" rpy="0.0 0 0"/>
  </joint>
  <link name="tool0"/>
</robot>
