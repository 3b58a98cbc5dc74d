# Parameters of the metric_depth node (ROS 2 params-file layout).
# Use: metric_depth --ros-args --params-file launch_configs/metric_depth.params.yaml
/metric_depth:
  ros__parameters:
    # student: the metric student on /camera/image_raw (one image, no warm-up).
    # teacher: /depth/relative × the latest valid /scale from ddso_scale (rides on the
    # kinematics; nothing until the first valid scale).
    mode: student
    # The student's weights (`metriscope train metric`, file depth.safetensors; marked
    # metric). Relative paths resolve against the workspace or $METRISCOPE_ROOT.
    weights: weights/metric_depth_sim.safetensors
    # Teacher mode: a scale older than this (s, relative to the depth's stamp) is not used.
    max_scale_age: 5.0
