<?xml version="1.0"?>
<!--
  Universal Robots UR5 as a serial-chain URDF: the same model as models/ur5.toml (see the sources
  cited there: Universal Robots' published DH parameters and masses, ROS-Industrial
  ur_description's cylinder inertias with the wrist radius typo corrected).

  Link frames: link i's frame is DH frame i−1 rotated by q_i about its z axis, so joint i's
  origin is DH row i−1's Tz(d) Tx(a) Rx(α) (xyz = "a 0 d", rpy = "α 0 0") and link i's inertial
  sits at DH row i's transform applied to the DH centre of mass, with rpy = "α_i 0 0" so that
  the inertia tensor is the DH-frame one. tool0 is DH frame 6 (the hand). "world" is the root;
  "base" (REP 103, base_link turned by π about z) is a massless fixed side branch, as in
  ur_description.
-->
<robot name="ur5">
  <link name="world"/>
  <joint name="world_joint" type="fixed">
    <parent link="world"/>
    <child link="base_link"/>
    <origin xyz="0 0 0" rpy="0 0 0"/>
  </joint>

  <link name="base_link">
    <inertial>
      <mass value="4.0"/>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <inertia ixx="0.00443333156" ixy="0" ixz="0" iyy="0.00443333156" iyz="0" izz="0.0072"/>
    </inertial>
  </link>

  <link name="base"/>
  <joint name="base_link-base_fixed_joint" type="fixed">
    <parent link="base_link"/>
    <child link="base"/>
    <origin xyz="0 0 0" rpy="0 0 3.141592653589793"/>
  </joint>

  <joint name="shoulder_pan_joint" type="revolute">
    <parent link="base_link"/>
    <child link="shoulder_link"/>
    <origin xyz="0 0 0" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-6.283185307179586" upper="6.283185307179586" effort="150" velocity="3.15"/>
  </joint>
  <link name="shoulder_link">
    <inertial>
      <mass value="3.7"/>
      <origin xyz="0 -0.00193 0.063549" rpy="1.5707963267948966 0 0"/>
      <inertia ixx="0.010267495893" ixy="0" ixz="0" iyy="0.00666" iyz="0" izz="0.010267495893"/>
    </inertial>
  </link>

  <joint name="shoulder_lift_joint" type="revolute">
    <parent link="shoulder_link"/>
    <child link="upper_arm_link"/>
    <origin xyz="0 0 0.089159" rpy="1.5707963267948966 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-6.283185307179586" upper="6.283185307179586" effort="150" velocity="3.15"/>
  </joint>
  <link name="upper_arm_link">
    <inertial>
      <mass value="8.393"/>
      <origin xyz="-0.2125 0 0.11336" rpy="0 0 0"/>
      <inertia ixx="0.0151074" ixy="0" ixz="0" iyy="0.22689067591" iyz="0" izz="0.22689067591"/>
    </inertial>
  </link>

  <joint name="elbow_joint" type="revolute">
    <parent link="upper_arm_link"/>
    <child link="forearm_link"/>
    <origin xyz="-0.425 0 0" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-3.141592653589793" upper="3.141592653589793" effort="150" velocity="3.15"/>
  </joint>
  <link name="forearm_link">
    <inertial>
      <mass value="2.275"/>
      <origin xyz="-0.24225 0 0.0265" rpy="0 0 0"/>
      <inertia ixx="0.004095" ixy="0" ixz="0" iyy="0.049443313556" iyz="0" izz="0.049443313556"/>
    </inertial>
  </link>

  <joint name="wrist_1_joint" type="revolute">
    <parent link="forearm_link"/>
    <child link="wrist_1_link"/>
    <origin xyz="-0.39225 0 0" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-6.283185307179586" upper="6.283185307179586" effort="28" velocity="3.2"/>
  </joint>
  <link name="wrist_1_link">
    <inertial>
      <mass value="1.219"/>
      <origin xyz="0 -0.01634 0.10735" rpy="1.5707963267948966 0 0"/>
      <inertia ixx="0.0025599" ixy="0" ixz="0" iyy="0.0021942" iyz="0" izz="0.0025599"/>
    </inertial>
  </link>

  <joint name="wrist_2_joint" type="revolute">
    <parent link="wrist_1_link"/>
    <child link="wrist_2_link"/>
    <origin xyz="0 0 0.10915" rpy="1.5707963267948966 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-6.283185307179586" upper="6.283185307179586" effort="28" velocity="3.2"/>
  </joint>
  <link name="wrist_2_link">
    <inertial>
      <mass value="1.219"/>
      <origin xyz="0 0.01634 0.09285" rpy="-1.5707963267948966 0 0"/>
      <inertia ixx="0.0025599" ixy="0" ixz="0" iyy="0.0021942" iyz="0" izz="0.0025599"/>
    </inertial>
  </link>

  <joint name="wrist_3_joint" type="continuous">
    <parent link="wrist_2_link"/>
    <child link="wrist_3_link"/>
    <origin xyz="0 0 0.09465" rpy="-1.5707963267948966 0 0"/>
    <axis xyz="0 0 1"/>
  </joint>
  <link name="wrist_3_link">
    <inertial>
      <mass value="0.1879"/>
      <origin xyz="0 0 0.081141" rpy="0 0 0"/>
      <inertia ixx="0.00039459" ixy="0" ixz="0" iyy="0.00039459" iyz="0" izz="0.00033822"/>
    </inertial>
  </link>

  <joint name="wrist_3_link-tool0_fixed_joint" type="fixed">
    <parent link="wrist_3_link"/>
    <child link="tool0"/>
    <origin xyz="0 0 0.0823" rpy="0 0 0"/>
  </joint>
  <link name="tool0"/>
</robot>
