<?xml version="1.0"?>
<!--
  TEO (Universidad Carlos III de Madrid): fixed trunk and right arm (6 DoF) holding a whiteboard marker.

  Written from the facts of roboticslab-uc3m's public data:
    * roboticslab-uc3m/teo-configuration-files @ e63a7927cd8f (LGPL-2.1):
      share/contexts/kinematics/teo-fixedTrunk-rightArm-fetch.ini (DH chain, H0, HN),
      share/robots/teo/nodes/id15..id20-ipos.ini (soft joint limits), common-ipos.ini (maxVel 50 deg/s).
    * roboticslab-uc3m/teo-gz-sim-models @ 1c0bd001585a (LGPL-2.1):
      models/teo/parts/{root,trunk,rightArm}.sdf, models/teo_lacqueyFetch/parts/rightLacqueyFetch.sdf
      (masses, inertias, centres of mass) and models/*/meshes/collision/*.stl (bounding boxes that size
      the primitive collision and visual geometry below).
    * Lengths as listed in roboticslab-uc3m/teo-developer-manual (docs/csv/lengths.csv), cited only.
  Licence: this file is a derivative of LGPL-2.1 data and is therefore distributed under the
  GNU Lesser General Public License v2.1 (see robots/teo/README.md).

  Frames: every link frame is parallel to the root frame RootWaist (X forward, Y left, Z up) at q = 0,
  so each joint axis is a root axis and every joint is positive by the right-hand rule about it.
  At q = 0 the arm hangs straight down. Lengths: shoulder lateral offset 0.34692, trunk joints 0.1932
  above the root, shoulder 0.305 above the trunk joints, upper arm 0.32901, forearm 0.215 (elbow to
  wrist pitch axis), wrist axis to F/T flange 0.09, flange to TCP 0.0975.
  The marker (an assumption: the paper does not give the grasp) is not in this file: it is added at
  RightArmTCP_link from conf/arm/teo.yaml (marker), held along z_tcp with its tip 0.10 m beyond the TCP.
-->
<robot name="teo_right_arm">

  <!-- Colours of the gz-sim model (parts/*.sdf): light blue-grey arm, red torso, black pelvis. -->
  <material name="teo_grey"><color rgba="0.792157 0.819608 0.933333 1"/></material>
  <material name="teo_red"><color rgba="0.905882 0 0.172549 1"/></material>
  <material name="teo_black"><color rgba="0.08 0.08 0.09 1"/></material>

  <!-- Root frame: pelvis centre on the trunk axis, 0.845 m above the soles. Pelvis box from RootWaist_links.stl. -->
  <link name="RootWaist">
    <inertial>
      <origin xyz="-0.010985 -0.000323 0.033148"/>
      <mass value="2.5"/>
      <inertia ixx="0.02" ixy="0" ixz="0" iyy="0.02" iyz="0" izz="0.03"/>
    </inertial>
    <visual>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <geometry><mesh filename="meshes/RootWaist_links.stl"/></geometry>
      <material name="teo_black"/>
    </visual>
    <collision>
      <origin xyz="-0.0181 -0.0002 0.0676"/>
      <geometry><box size="0.3122 0.4996 0.1352"/></geometry>
    </collision>
  </link>

  <!-- Trunk (AxialTrunk and FrontalTrunk held at 0): torso box from RootWaist.stl, 14.24 kg + 1 kg (AxialWaist). -->
  <joint name="FixedTrunk" type="fixed">
    <parent link="RootWaist"/>
    <child link="FrontalTrunk"/>
    <origin xyz="0 0 0.1932" rpy="0 0 0"/>
  </joint>
  <link name="FrontalTrunk">
    <inertial>
      <origin xyz="0.032985 -0.007876 0.220667"/>
      <mass value="15.23545"/>
      <inertia ixx="0.25" ixy="0" ixz="0" iyy="0.2" iyz="0" izz="0.12"/>
    </inertial>
    <visual>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <geometry><mesh filename="meshes/AxialWaist.stl"/></geometry>
      <material name="teo_black"/>
    </visual>
    <visual>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <geometry><mesh filename="meshes/RootWaist.stl"/></geometry>
      <material name="teo_red"/>
    </visual>
    <collision>
      <origin xyz="0.03605 0 0.154"/>
      <geometry><box size="0.1679 0.5258 0.398"/></geometry>
    </collision>
  </link>

  <!-- 0: FrontalRightShoulder, pitch about +Y through the shoulder centre (0, -0.34692, 0.4982) in RootWaist. -->
  <joint name="FrontalRightShoulder" type="revolute">
    <parent link="FrontalTrunk"/>
    <child link="FrontalRightShoulder_link"/>
    <origin xyz="0 -0.34692 0.305" rpy="0 0 0"/>
    <axis xyz="0 1 0"/>
    <limit lower="-1.712168" upper="1.850049" velocity="0.872665" effort="150"/>
  </joint>
  <link name="FrontalRightShoulder_link">
    <inertial>
      <origin xyz="-0.002267 0.027836 0.008456"/>
      <mass value="2.0"/>
      <inertia ixx="0.004226791" ixy="0.0000844" ixz="-0.0000117" iyy="0.002127281" iyz="-0.000280493" izz="0.004093161"/>
    </inertial>
    <visual>
      <origin xyz="0 0.084 0" rpy="0 0 0"/>
      <geometry><mesh filename="meshes/FrontalRightShoulder.stl"/></geometry>
      <material name="teo_grey"/>
    </visual>
    <collision>
      <origin xyz="-0.0028 0.02895 0.006"/>
      <geometry><box size="0.07 0.1261 0.082"/></geometry>
    </collision>
  </link>

  <!-- 1: SagittalRightShoulder, roll about +X through the shoulder centre. -->
  <joint name="SagittalRightShoulder" type="revolute">
    <parent link="FrontalRightShoulder_link"/>
    <child link="SagittalRightShoulder_link"/>
    <origin xyz="0 0 0" rpy="0 0 0"/>
    <axis xyz="1 0 0"/>
    <limit lower="-1.317724" upper="0.390954" velocity="0.872665" effort="150"/>
  </joint>
  <link name="SagittalRightShoulder_link">
    <inertial>
      <origin xyz="-0.008472 -0.004826 -0.027321"/>
      <mass value="1.0"/>
      <inertia ixx="0.001610932" ixy="-0.000069" ixz="-0.000214886" iyy="0.002187776" iyz="-0.000069" izz="0.001173533"/>
    </inertial>
    <visual>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <geometry><mesh filename="meshes/SagittalRightShoulder.stl"/></geometry>
      <material name="teo_grey"/>
    </visual>
    <collision>
      <origin xyz="-0.007 -0.0002 -0.02885"/>
      <geometry><box size="0.078 0.0697 0.1279"/></geometry>
    </collision>
  </link>

  <!-- 2: AxialRightShoulder, yaw about +Z along the upper arm (link = upper arm, elbow 0.32901 below). -->
  <joint name="AxialRightShoulder" type="revolute">
    <parent link="SagittalRightShoulder_link"/>
    <child link="AxialRightShoulder_link"/>
    <origin xyz="0 0 0" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-1.398009" upper="0.994838" velocity="0.872665" effort="150"/>
  </joint>
  <link name="AxialRightShoulder_link">
    <inertial>
      <origin xyz="0.000347 0.000245 -0.221628"/>
      <mass value="1.0"/>
      <inertia ixx="0.006925108" ixy="0" ixz="0" iyy="0.006741634" iyz="-0.0000397" izz="0.000611796"/>
    </inertial>
    <visual>
      <origin xyz="0 0 -0.329" rpy="0 0 0"/>
      <geometry><mesh filename="meshes/AxialRightShoulder.stl"/></geometry>
      <material name="teo_grey"/>
    </visual>
    <collision>
      <origin xyz="0 -0.0005 -0.222"/>
      <geometry><cylinder radius="0.031" length="0.22"/></geometry>
    </collision>
  </link>

  <!-- 3: FrontalRightElbow, pitch about +Y at (0, -0.34692, 0.16919) in RootWaist. -->
  <joint name="FrontalRightElbow" type="revolute">
    <parent link="AxialRightShoulder_link"/>
    <child link="FrontalRightElbow_link"/>
    <origin xyz="0 0 -0.32901" rpy="0 0 0"/>
    <axis xyz="0 1 0"/>
    <limit lower="-1.738348" upper="1.717404" velocity="0.872665" effort="150"/>
  </joint>
  <link name="FrontalRightElbow_link">
    <inertial>
      <origin xyz="0.000237 -0.00004 -0.04998"/>
      <mass value="1.0"/>
      <inertia ixx="0.002590029" ixy="0" ixz="0" iyy="0.00262307" iyz="0" izz="0.000446024"/>
    </inertial>
    <visual>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <geometry><mesh filename="meshes/FrontalRightElbow.stl"/></geometry>
      <material name="teo_grey"/>
    </visual>
    <collision>
      <origin xyz="0 0.00025 -0.05"/>
      <geometry><box size="0.069 0.0613 0.17"/></geometry>
    </collision>
  </link>

  <!-- 4: AxialRightWrist, yaw about +Z along the forearm; frame placed on the wrist pitch axis, 0.215 below the elbow. -->
  <joint name="AxialRightWrist" type="revolute">
    <parent link="FrontalRightElbow_link"/>
    <child link="AxialRightWrist_link"/>
    <origin xyz="0 0 -0.215" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-1.403245" upper="1.738348" velocity="0.872665" effort="150"/>
  </joint>
  <link name="AxialRightWrist_link">
    <inertial>
      <origin xyz="-0.001151 0.000603 0.02464"/>
      <mass value="0.63"/>
      <inertia ixx="0.000701463" ixy="-0.0000105" ixz="-0.0000109" iyy="0.000612806" iyz="0.0000115" izz="0.000326949"/>
    </inertial>
    <visual>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <geometry><mesh filename="meshes/AxialRightWrist.stl"/></geometry>
      <material name="teo_grey"/>
    </visual>
    <collision>
      <origin xyz="0 0 0.02515"/>
      <geometry><cylinder radius="0.026" length="0.0951"/></geometry>
    </collision>
  </link>

  <!-- 5: FrontalRightWrist, pitch about +Y at (0, -0.34692, -0.04581) in RootWaist. Link = wrist + Lacquey Fetch hand
       (1.17 kg together); palm and finger boxes from FrontalRightWristWithHand.stl, the finger box narrowed
       to the closed grasp around the marker. -->
  <joint name="FrontalRightWrist" type="revolute">
    <parent link="AxialRightWrist_link"/>
    <child link="FrontalRightWrist_link"/>
    <origin xyz="0 0 0" rpy="0 0 0"/>
    <axis xyz="0 1 0"/>
    <limit lower="-2.008874" upper="0.780162" velocity="0.872665" effort="150"/>
  </joint>
  <link name="FrontalRightWrist_link">
    <inertial>
      <origin xyz="-0.0014 0.0 -0.148"/>
      <mass value="1.17"/>
      <inertia ixx="0.0087" ixy="0" ixz="0.0001" iyy="0.0085" iyz="0" izz="0.0019"/>
    </inertial>
    <visual>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <geometry><mesh filename="meshes/FrontalRightWristWithHand.stl"/></geometry>
      <material name="teo_grey"/>
    </visual>
    <collision>
      <origin xyz="0 0 -0.0725"/>
      <geometry><box size="0.1432 0.09 0.195"/></geometry>
    </collision>
    <collision>
      <origin xyz="0 0 -0.2091"/>
      <geometry><box size="0.07 0.06 0.0882"/></geometry>
    </collision>
  </link>

  <!-- F/T sensor flange, 0.09 below the wrist pitch axis. -->
  <joint name="RightSensorPlate" type="fixed">
    <parent link="FrontalRightWrist_link"/>
    <child link="RightSensorPlate_link"/>
    <origin xyz="0 0 -0.09" rpy="0 0 0"/>
  </joint>
  <link name="RightSensorPlate_link"/>

  <!-- RightArmTCP of the Lacquey Fetch hand: 0.0975 below the flange, z_tcp out of the hand (RotY(180 deg)). -->
  <joint name="RightArmTCP" type="fixed">
    <parent link="RightSensorPlate_link"/>
    <child link="RightArmTCP_link"/>
    <origin xyz="0 0 -0.0975" rpy="0 3.14159265358979 0"/>
  </joint>
  <link name="RightArmTCP_link"/>

</robot>
