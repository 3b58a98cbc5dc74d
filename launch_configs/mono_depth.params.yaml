# Parameters of the mono_depth node (ROS 2 params-file layout).
# Use: mono_depth --ros-args --params-file launch_configs/mono_depth.params.yaml
/mono_depth:
  ros__parameters:
    # DepthNet weights (safetensors from `metriscope train depth`, file depth.safetensors);
    # relative paths resolve against the metriscope workspace or $METRISCOPE_ROOT.
    weights: weights/mono_depth_sim.safetensors
    # Network input size; leave unset to use the size stored with the weights.
    # input_width: 320
    # input_height: 256
