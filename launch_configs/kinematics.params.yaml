# Parameters of the kinematics node (ROS 2 params-file layout).
# Use: kinematics --ros-args --params-file launch_configs/kinematics.params.yaml
/kinematics:
  ros__parameters:
    # A file (relative paths resolve against the metriscope workspace, or $METRISCOPE_ROOT),
    # or set robot_description to the URDF text instead, as robot_state_publisher takes it.
    urdf_path: urdf/endoscope_arm.urdf
    base_frame: base_link
    camera_frame: camera_optical_frame
    # clamp: positions past a limit are clamped (and warned about); reject: the joint
    # state is rejected.
    limit_policy: clamp
    limit_tolerance: 1.0e-9
