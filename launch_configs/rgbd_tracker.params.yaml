# Parameters of the rgbd_tracker node (ROS 2 params-file layout).
/rgbd_tracker:
  ros__parameters:
    odom_frame: tracker_odom
    # Track at the input's resolution divided by this (image, depth and camera binned
    # by block means; 4 takes 1280×1024 endoscope frames to 320×256).
    input_binning: 1
    pyramid_levels: 3
    # Every n-th pixel of the finest level (n − 1 on the next): speed against accuracy.
    finest_stride: 3
    # Photometric term against the geometric one (both whitened by their robust spread).
    # 100 for depth from the network (TrackerConfig::network_depth: its depth is
    # temporally inconsistent, and the geometric term fits that); 1.0 for sensor or
    # ground-truth depth.
    photometric_weight: 100.0
    # Largest plausible motion between frames: fraction of the median depth, radians.
    max_translation: 0.25
    max_rotation: 0.35
    # A new keyframe after this much motion (fraction of the depth, radians) or overlap.
    keyframe_translation: 0.05
    keyframe_rotation: 0.1
    keyframe_overlap: 0.8
    # Failures in a row before the odometry restarts from the last pose.
    max_failures: 5
    # Specular highlights (any channel ≥ highlight_threshold, grown by highlight_dilation
    # pixels) are left out of the tracking behind /tracker/pose: the light moves with the
    # scope, so they slide over the tissue and pull the translation (the scale) towards
    # zero. The frames are then tracked a second time with all pixels onto
    # /tracker/pose_with_highlights, whose rotation ddso_scale uses for the time offset
    # (twice the tracking cost). 256 = off (one tracking, /tracker/pose with all pixels).
    highlight_threshold: 245
    highlight_dilation: 2
    # Run the tracking with the highlights on a second thread beside the main one: the
    # same poses, 1.5x faster alone (300 frames offline: 9.8 → 6.4 s, CPU +13 %), but in
    # the graph on two cores it takes the networks' CPU (at 25 fps they handled 237 and
    # 204 frames instead of 286 and 291). On for a machine with cores to spare.
    parallel_trackings: false
