<?xml version='1.0' encoding='utf-8'?>
<robot name="panda">
  
  
  
  
  
  
  <link name="base">
      </link>
  <joint name="fer_base_joint" type="fixed">
    <parent link="base" />
    <child link="fer_link0" />
    <origin rpy="0 0 0" xyz="0 0 0" />
  </joint>
  
  <link name="fer_link0">
    <visual>
      <geometry>
        <mesh filename="meshes/visual/link0.dae" />
      </geometry>
    </visual>
    <collision>
      <geometry>
        <mesh filename="meshes/collision/link0.stl" />
      </geometry>
    </collision>
    <inertial>
      <origin rpy="0 0 0" xyz="-0.0172 0.0004 0.0745" />
      <mass value="2.3966" />
      <inertia ixx="0.009" ixy="0.0" ixz="0.002" iyy="0.0115" iyz="0.0" izz="0.0085" />
    </inertial>
  </link>
  
  <link name="fer_link1">
    <visual>
      <geometry>
        <mesh filename="meshes/visual/link1.dae" />
      </geometry>
    </visual>
    <collision>
      <geometry>
        <mesh filename="meshes/collision/link1.stl" />
      </geometry>
    </collision>
    <inertial>
      <origin rpy="0 0 0" xyz="0.00033 -0.02204 -0.04762" />
      <mass value="2.7907" />
      <inertia ixx="0.01564782655" ixy="5.31236e-06" ixz="-3.676721e-05" iyy="0.01439883526" iyz="-0.00248480843" izz="0.00500443991" />
    </inertial>
  </link>
  <joint name="fer_joint1" type="revolute">
    <origin rpy="0 0 0" xyz="0 0 0.333" />
    <parent link="fer_link0" />
    <child link="fer_link1" />
    <axis xyz="0 0 1" />
    <limit effort="87.0" lower="-2.8973" upper="2.8973" velocity="2.175" />
    <safety_controller k_position="100.0" k_velocity="40.0" soft_lower_limit="-2.8973" soft_upper_limit="2.8973" />
    <dynamics damping="0.003" friction="0.2" />
  </joint>
  
  <link name="fer_link2">
    <visual>
      <geometry>
        <mesh filename="meshes/visual/link2.dae" />
      </geometry>
    </visual>
    <collision>
      <geometry>
        <mesh filename="meshes/collision/link2.stl" />
      </geometry>
    </collision>
    <inertial>
      <origin rpy="0 0 0" xyz="0.00038 -0.09211 0.01908" />
      <mass value="2.542" />
      <inertia ixx="0.01662427728" ixy="3.086077e-05" ixz="8.3594e-06" iyy="0.00462501261" iyz="0.0035589983" izz="0.01545124526" />
    </inertial>
  </link>
  <joint name="fer_joint2" type="revolute">
    <origin rpy="-1.570796326794897 0 0" xyz="0 0 0" />
    <parent link="fer_link1" />
    <child link="fer_link2" />
    <axis xyz="0 0 1" />
    <limit effort="87.0" lower="-1.7628" upper="1.7628" velocity="2.175" />
    <safety_controller k_position="100.0" k_velocity="40.0" soft_lower_limit="-1.7628" soft_upper_limit="1.7628" />
    <dynamics damping="0.003" friction="0.2" />
  </joint>
  
  <link name="fer_link3">
    <visual>
      <geometry>
        <mesh filename="meshes/visual/link3.dae" />
      </geometry>
    </visual>
    <collision>
      <geometry>
        <mesh filename="meshes/collision/link3.stl" />
      </geometry>
    </collision>
    <inertial>
      <origin rpy="0 0 0" xyz="0.05152 0.01696 -0.02971" />
      <mass value="2.2513" />
      <inertia ixx="0.00631741992" ixy="0.00097309955" ixz="0.00292525834" iyy="0.00866285493" iyz="0.00093469224" izz="0.00657804051" />
    </inertial>
  </link>
  <joint name="fer_joint3" type="revolute">
    <origin rpy="1.570796326794897 0 0" xyz="0 -0.316 0" />
    <parent link="fer_link2" />
    <child link="fer_link3" />
    <axis xyz="0 0 1" />
    <limit effort="87.0" lower="-2.8973" upper="2.8973" velocity="2.175" />
    <safety_controller k_position="100.0" k_velocity="40.0" soft_lower_limit="-2.8973" soft_upper_limit="2.8973" />
    <dynamics damping="0.003" friction="0.2" />
  </joint>
  
  <link name="fer_link4">
    <visual>
      <geometry>
        <mesh filename="meshes/visual/link4.dae" />
      </geometry>
    </visual>
    <collision>
      <geometry>
        <mesh filename="meshes/collision/link4.stl" />
      </geometry>
    </collision>
    <inertial>
      <origin rpy="0 0 0" xyz="-0.05113 0.05825 0.01698" />
      <mass value="2.2037" />
      <inertia ixx="0.00784585566" ixy="-0.00339591957" ixz="0.00158704074" iyy="0.00649543136" iyz="-0.00181477884" izz="0.01003079917" />
    </inertial>
  </link>
  <joint name="fer_joint4" type="revolute">
    <origin rpy="1.570796326794897 0 0" xyz="0.0825 0 0" />
    <parent link="fer_link3" />
    <child link="fer_link4" />
    <axis xyz="0 0 1" />
    <limit effort="87.0" lower="-3.0718" upper="-0.0698" velocity="2.175" />
    <safety_controller k_position="100.0" k_velocity="40.0" soft_lower_limit="-3.0718" soft_upper_limit="-0.0698" />
    <dynamics damping="0.003" friction="0.2" />
  </joint>
  
  <link name="fer_link5">
    <visual>
      <geometry>
        <mesh filename="meshes/visual/link5.dae" />
      </geometry>
    </visual>
    <collision>
      <geometry>
        <mesh filename="meshes/collision/link5.stl" />
      </geometry>
    </collision>
    <inertial>
      <origin rpy="0 0 0" xyz="-0.00005 0.03730 -0.09280" />
      <mass value="2.2855" />
      <inertia ixx="0.02297014781" ixy="-9.49345e-06" ixz="-2.063156e-05" iyy="0.02095060919" iyz="0.00382345782" izz="0.00430606551" />
    </inertial>
  </link>
  <joint name="fer_joint5" type="revolute">
    <origin rpy="-1.570796326794897 0 0" xyz="-0.0825 0.384 0" />
    <parent link="fer_link4" />
    <child link="fer_link5" />
    <axis xyz="0 0 1" />
    <limit effort="12.0" lower="-2.8973" upper="2.8973" velocity="2.61" />
    <safety_controller k_position="100.0" k_velocity="40.0" soft_lower_limit="-2.8973" soft_upper_limit="2.8973" />
    <dynamics damping="0.003" friction="0.2" />
  </joint>
  
  <link name="fer_link6">
    <visual>
      <geometry>
        <mesh filename="meshes/visual/link6.dae" />
      </geometry>
    </visual>
    <collision>
      <geometry>
        <mesh filename="meshes/collision/link6.stl" />
      </geometry>
    </collision>
    <inertial>
      <origin rpy="0 0 0" xyz="0.06572 -0.00371 0.00153" />
      <mass value="1.353" />
      <inertia ixx="0.00087964522" ixy="-0.00021487814" ixz="-0.00011911662" iyy="0.00277796968" iyz="1.274322e-05" izz="0.00286701969" />
    </inertial>
  </link>
  <joint name="fer_joint6" type="revolute">
    <origin rpy="1.570796326794897 0 0" xyz="0 0 0" />
    <parent link="fer_link5" />
    <child link="fer_link6" />
    <axis xyz="0 0 1" />
    <limit effort="12.0" lower="-0.0175" upper="3.7525" velocity="2.61" />
    <safety_controller k_position="100.0" k_velocity="40.0" soft_lower_limit="-0.0175" soft_upper_limit="3.7525" />
    <dynamics damping="0.003" friction="0.2" />
  </joint>
  
  <link name="fer_link7">
    <visual>
      <geometry>
        <mesh filename="meshes/visual/link7.dae" />
      </geometry>
    </visual>
    <collision>
      <geometry>
        <mesh filename="meshes/collision/link7.stl" />
      </geometry>
    </collision>
    <inertial>
      <origin rpy="0 0 0" xyz="0.00089 -0.00044 0.05491" />
      <mass value="0.35973" />
      <inertia ixx="0.00019541063" ixy="1.65231e-06" ixz="1.48826e-06" iyy="0.00019210361" iyz="-1.31132e-06" izz="0.00017936256" />
    </inertial>
  </link>
  <joint name="fer_joint7" type="revolute">
    <origin rpy="1.570796326794897 0 0" xyz="0.088 0 0" />
    <parent link="fer_link6" />
    <child link="fer_link7" />
    <axis xyz="0 0 1" />
    <limit effort="12.0" lower="-2.8973" upper="2.8973" velocity="2.61" />
    <safety_controller k_position="100.0" k_velocity="40.0" soft_lower_limit="-2.8973" soft_upper_limit="2.8973" />
    <dynamics damping="0.003" friction="0.2" />
  </joint>
  <link name="fer_link8" />
  <joint name="fer_joint8" type="fixed">
    <origin rpy="0 0 0" xyz="0 0 0.107" />
    <parent link="fer_link7" />
    <child link="fer_link8" />
  </joint>
  <joint name="fer_hand_joint" type="fixed">
    <parent link="fer_link8" />
    <child link="fer_hand" />
    <origin rpy="0 0 -0.7853981633974483" xyz="0 0 0" />
  </joint>
  
  <link name="fer_hand">
    <visual>
      <geometry>
        <mesh filename="meshes/visual/hand.dae" />
      </geometry>
    </visual>
    <collision>
      <geometry>
        <mesh filename="meshes/collision/hand.stl" />
      </geometry>
    </collision>
    <inertial>
      <origin rpy="0 0 0" xyz="-0.0000376 0.0119128 0.0207260" />
      <mass value="0.6544" />
      <inertia ixx="0.00186" ixy="0.0" ixz="0.0" iyy="0.0003" iyz="-2e-05" izz="0.00174" />
    </inertial>
  </link>
  
  <link name="fer_hand_tcp" />
  <joint name="fer_hand_tcp_joint" type="fixed">
    <origin rpy="0 0 0" xyz="0 0 0.1034" />
    <parent link="fer_hand" />
    <child link="fer_hand_tcp" />
  </joint>
  <link name="fer_leftfinger">
    <visual>
      <geometry>
        <mesh filename="meshes/visual/finger.dae" />
      </geometry>
    </visual>
    
    <collision>
      <origin rpy="0 0 0" xyz="0 18.5e-3 11e-3" />
      <geometry>
        <box size="22e-3 15e-3 20e-3" />
      </geometry>
    </collision>
    
    <collision>
      <origin rpy="0 0 0" xyz="0 6.8e-3 2.2e-3" />
      <geometry>
        <box size="22e-3 8.8e-3 3.8e-3" />
      </geometry>
    </collision>
    
    <collision>
      <origin rpy="0.5235987755982988 0 0" xyz="0 15.9e-3 28.35e-3" />
      <geometry>
        <box size="17.5e-3 7e-3 23.5e-3" />
      </geometry>
    </collision>
    
    <collision>
      <origin rpy="0 0 0" xyz="0 7.58e-3 45.25e-3" />
      <geometry>
        <box size="17.5e-3 15.2e-3 18.5e-3" />
      </geometry>
    </collision>
    <inertial>
      <origin rpy="0 0 0" xyz="0 0.0152850 0.0219675" />
      <mass value="0.0291" />
      <inertia ixx="8.49e-06" ixy="0.0" ixz="0.0" iyy="8.53e-06" iyz="-1.06e-06" izz="1.77e-06" />
    </inertial>
  </link>
  <link name="fer_rightfinger">
    <visual>
      <origin rpy="0 0 0" xyz="0 0 0" />
      <geometry>
        <mesh filename="meshes/visual/finger.dae" />
      </geometry>
    </visual>
    
    <collision>
      <origin rpy="0 0 0" xyz="0 18.5e-3 11e-3" />
      <geometry>
        <box size="22e-3 15e-3 20e-3" />
      </geometry>
    </collision>
    
    <collision>
      <origin rpy="0 0 0" xyz="0 6.8e-3 2.2e-3" />
      <geometry>
        <box size="22e-3 8.8e-3 3.8e-3" />
      </geometry>
    </collision>
    
    <collision>
      <origin rpy="-0.5235987755982988 0 3.141592653589793" xyz="0 15.9e-3 28.35e-3" />
      <geometry>
        <box size="17.5e-3 7e-3 23.5e-3" />
      </geometry>
    </collision>
    
    <collision>
      <origin rpy="0 0 0" xyz="0 7.58e-3 45.25e-3" />
      <geometry>
        <box size="17.5e-3 15.2e-3 18.5e-3" />
      </geometry>
    </collision>
    <inertial>
      <origin rpy="0 0 0" xyz="0 0.0152850 0.0219675" />
      <mass value="0.0291" />
      <inertia ixx="8.49e-06" ixy="0.0" ixz="0.0" iyy="8.53e-06" iyz="-1.06e-06" izz="1.77e-06" />
    </inertial>
  </link>
  <joint name="fer_finger_joint1" type="fixed">
    <parent link="fer_hand" />
    <child link="fer_leftfinger" />
    <origin rpy="0 0 0" xyz="0 0.009 0.0584" />
    </joint>
  <joint name="fer_finger_joint2" type="fixed">
    <parent link="fer_hand" />
    <child link="fer_rightfinger" />
    <origin rpy="0 0 3.141592653589793" xyz="0 -0.009 0.0584" />
    </joint>
</robot>