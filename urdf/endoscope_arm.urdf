<?xml version="1.0"?>
<!--
  Endoscope camera manipulator modelled on the da Vinci / dVRK ECM (Classic): a remote
  centre of motion (RCM) where the yaw and pitch axes meet and the insertion axis slides
  through, a roll about the scope shaft, a 30 degree scope tip and the camera optical frame
  (REP 103: z forward, x right, y down) with a small hand-eye offset from the tip.

  Limits follow sawIntuitiveResearchKit share/kinematic/ecm.json: yaw +-90 deg,
  pitch -44..65 deg, insertion 0..0.255 m, roll +-88 deg. The RCM sits where dvrk_model puts
  it (0.6126, 0, 0.1016) from base_link. The pitch parallelogram is modelled by three mimic
  joints on a branch (pitch_back, pitch_bottom, pitch_end); they carry no camera motion.

  Units: metres, radians. Frames: base_link x forward, y left, z up (REP 103).
-->
<robot name="endoscope_arm">
  <link name="base_link"/>
  <link name="rcm_link"/>
  <link name="yaw_link"/>
  <link name="pitch_link"/>
  <link name="pitch_back_link"/>
  <link name="pitch_bottom_link"/>
  <link name="pitch_end_link"/>
  <link name="insertion_link"/>
  <link name="roll_link">
    <visual>
      <origin xyz="0 0 -0.2" rpy="0 0 0"/>
      <geometry><cylinder radius="0.005" length="0.4"/></geometry>
    </visual>
  </link>
  <link name="scope_tip_link"/>
  <link name="camera_optical_frame"/>

  <!-- Fixed mounting of the RCM relative to the arm base. -->
  <joint name="rcm_mount" type="fixed">
    <parent link="base_link"/>
    <child link="rcm_link"/>
    <origin xyz="0.6126 0 0.1016" rpy="0 0 0"/>
  </joint>

  <!-- Yaw about the vertical axis through the RCM. -->
  <joint name="yaw" type="revolute">
    <parent link="rcm_link"/>
    <child link="yaw_link"/>
    <origin xyz="0 0 0" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-1.5707963267948966" upper="1.5707963267948966" effort="10" velocity="1"/>
  </joint>

  <!-- Pitch about the lateral axis through the RCM. -->
  <joint name="pitch" type="revolute">
    <parent link="yaw_link"/>
    <child link="pitch_link"/>
    <origin xyz="0 0 0" rpy="0 0 0"/>
    <axis xyz="0 1 0"/>
    <limit lower="-0.767944870877505" upper="1.1344640137963142" effort="10" velocity="1"/>
  </joint>

  <!-- Parallelogram links (mimic the pitch; a branch of the tree). -->
  <joint name="pitch_back" type="revolute">
    <parent link="yaw_link"/>
    <child link="pitch_back_link"/>
    <origin xyz="-0.1 0 0.25" rpy="0 0 0"/>
    <axis xyz="0 1 0"/>
    <limit lower="-3.14159" upper="3.14159" effort="10" velocity="1"/>
    <mimic joint="pitch" multiplier="1" offset="0"/>
  </joint>
  <joint name="pitch_bottom" type="revolute">
    <parent link="pitch_back_link"/>
    <child link="pitch_bottom_link"/>
    <origin xyz="0 0 -0.2" rpy="0 0 0"/>
    <axis xyz="0 1 0"/>
    <limit lower="-3.14159" upper="3.14159" effort="10" velocity="1"/>
    <mimic joint="pitch" multiplier="-1" offset="0"/>
  </joint>
  <joint name="pitch_end" type="revolute">
    <parent link="pitch_bottom_link"/>
    <child link="pitch_end_link"/>
    <origin xyz="0.1 0 0" rpy="0 0 0"/>
    <axis xyz="0 1 0"/>
    <limit lower="-3.14159" upper="3.14159" effort="10" velocity="1"/>
    <mimic joint="pitch" multiplier="1" offset="0"/>
  </joint>

  <!-- Insertion along the scope shaft through the RCM; at zero pitch the shaft points
       straight down (the origin turns z down). -->
  <joint name="insertion" type="prismatic">
    <parent link="pitch_link"/>
    <child link="insertion_link"/>
    <origin xyz="0 0 0" rpy="3.141592653589793 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="0" upper="0.255" effort="10" velocity="0.1"/>
  </joint>

  <!-- Roll about the shaft. -->
  <joint name="roll" type="revolute">
    <parent link="insertion_link"/>
    <child link="roll_link"/>
    <origin xyz="0 0 0" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-1.5358897417550099" upper="1.5358897417550099" effort="10" velocity="1"/>
  </joint>

  <!-- Scope tip: 0.7 mm past the RCM at zero insertion (ECM DH: -0.3822 + 0.3829 m);
       a 30 degree scope looks 30 degrees off the shaft axis. -->
  <joint name="scope_tip" type="fixed">
    <parent link="roll_link"/>
    <child link="scope_tip_link"/>
    <origin xyz="0 0 0.0007" rpy="0.5235987755982988 0 0"/>
  </joint>

  <!-- Hand-eye offset: the optical centre is not exactly on the tip frame. -->
  <joint name="camera_optical" type="fixed">
    <parent link="scope_tip_link"/>
    <child link="camera_optical_frame"/>
    <origin xyz="0.0012 -0.0008 0.0025" rpy="0.004 -0.006 0.01"/>
  </joint>
</robot>
