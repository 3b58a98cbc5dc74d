# Parameters of the surfel_fusion node (ROS 2 params-file layout): ElasticFusion-style
# fusion of /camera/image_raw + /metric_depth, with the robot's kinematics as the motion
# prior. Gates are fractions of the depth (the scene is 30–150 mm away); the values are
# the node's defaults (README, "Surfel fusion").
# Use: surfel_fusion --ros-args --params-file launch_configs/surfel_fusion.params.yaml
/surfel_fusion:
  ros__parameters:
    # Map: most surfels kept (36 B each on /surfel_cloud, ~48 B in memory), and what to
    # give up when full: evict_stale (unstable, then inactive, least recently seen first)
    # or refuse_new.
    capacity: 1500000
    capacity_policy: evict_stale
    # Depth used (m); outside is ignored.
    min_depth: 0.002
    max_depth: 0.5
    # Association: along-ray distance gate (fraction of the depth), normal gate (rad).
    depth_gate: 0.03
    normal_gate: 0.5
    # ElasticFusion's confidence threshold (stable from 10), unstable surfels removed after
    # 20 frames unseen, inactive after 200.
    confidence_threshold: 10.0
    unstable_age: 20
    time_window: 200
    # Free-space violation: the current depth lies this fraction of the depth behind.
    free_space_gate: 0.05
    # Fuse at the input's resolution divided by this (image, metric depth and camera
    # binned; a depth block straddling an edge is left out; 4 takes 1280×1024 to 320×256).
    input_binning: 1
    # Tracking: ICP distance gate (fraction of the depth), photometric information weight
    # against ICP (both whitened; 10 lets the image lead where network depth is
    # inconsistent from frame to frame: README, "Surfel fusion"), finest-level pixel stride.
    icp_distance: 0.05
    photometric_weight: 10.0
    finest_stride: 2
    # Kinematics: /kinematics/camera_pose interpolated at stamp + offset (s; ddso_scale
    # logs the offset it finds) as each frame's initial guess; optionally a weak prior in
    # the solve (σ in m and rad; 0 and 0 = off).
    use_kinematics: true
    kinematic_time_offset: 0.0
    kinematic_prior_translation: 0.0
    kinematic_prior_rotation: 0.0
    # Depth scale: solve for each frame's depth unit against the map (σ of its log; 0 =
    # off, the depth's unit trusted) and fuse the frame in the map's unit, the map's unit
    # following the frames' mean over at most depth_unit_window frames. Off here (the
    # node's default); the launch files set 0.05 when metric_depth runs as the teacher:
    # on the teacher's depth it passed ADR 0028's third rule (F-score at 2 mm after ICP
    # 0.41 → 0.69, ATE 1.41 → 0.99 mm), on the student's the same rule fails. Set 0.05 by
    # hand when fusing the teacher's /metric_depth outside the launch files.
    depth_scale_prior: 0.0
    depth_unit_window: 300
    # Frames waiting for their kinematics before being fused without them.
    max_pending: 3
    # Outputs: /surfel_cloud at most this often (Hz of stamps; 0 = every frame), all stable
    # surfels or only the active ones; /fusion/pose and /tf in map_frame; the /tf child is
    # the image's frame unless tf_child_frame is set (set it when the kinematics already
    # give the camera frame a parent in /tf); the final map as PLY when ply_path is set.
    cloud_rate: 1.0
    cloud_content: all
    map_frame: map
    # first_camera: the map frame is the first fused camera; kinematics: the robot's base
    # frame (the first fused camera placed at its kinematic pose).
    map_origin: first_camera
    tf_child_frame: ""
    ply_path: ""
