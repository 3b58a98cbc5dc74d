# Parameters of the ddso_scale node (ROS 2 params-file layout).
/ddso_scale:
  ros__parameters:
    # online: causal estimate per frame; offline: centred window, published at the end.
    mode: online
    # Ratios in the sliding window (N) and the fewest for a valid estimate.
    window: 40
    min_ratios: 15
    # Kinematic baseline of each ratio (m) and how many frames back it may reach.
    min_translation: 0.001
    max_span: 25
    # Ratios further than this many robust sigmas (log domain) are outliers.
    outlier_sigmas: 3.0
    # Kinematics-to-video offset (s, added to image stamps), or estimate it.
    time_offset: 0.0
    estimate_time_offset: false
    max_time_offset: 0.2
    offset_warmup: 60
    frame_id: camera_optical_frame
