# The metriscope node graph against a live robot (or anything that publishes its topics):
# /camera/image_raw, /camera/camera_info, /joint_states in; /metric_depth, /surfel_cloud,
# /fusion/pose, /scale, /tf out (docs/topics.md). Nodes only: no player, no recorder.
#   metriscope launch launch_configs/live.launch.yaml [metric_mode:=teacher] [use_sim_time:=true]
# Uses only standard ROS 2 launch tags, so `ros2 launch` reads it too where the metriscope
# binaries are installed as package `metriscope`.
launch:
- arg: {name: metric_mode, default: student, choice: [{value: student}, {value: teacher}], description: "metric_depth's mode: student (one image, no warm-up) or teacher (relative depth × the kinematic scale)"}
- arg: {name: use_sim_time, default: "false", description: "follow /clock (set true when a bag is played with --clock)"}
- arg: {name: mono_weights, default: "$(find-pkg-share metriscope)/weights/mono_depth_sim.safetensors", description: "mono_depth's relative-depth weights"}
- arg: {name: metric_weights, default: "$(find-pkg-share metriscope)/weights/metric_depth_sim.safetensors", description: "metric_depth's student weights"}
- arg: {name: ply, default: "", description: "surfel_fusion writes its final map to this PLY at shutdown (empty: none)"}
- arg: {name: rrd, default: "", description: "the viz node saves a rerun recording of every contract topic to this .rrd (empty: none)"}
- arg: {name: viewer, default: "", description: "the viz node streams to the rerun viewer at this address (default: rerun+http://127.0.0.1:9876/proxy; empty: none)"}
- arg: {name: spawn_viewer, default: "false", description: "the viz node starts a rerun viewer (the rerun program on PATH) and streams to it"}
- arg: {name: rrd_image_every, default: "1", description: "the viz node logs every n-th image and depth image (recordings hold ~1 MB a frame at 320x256)"}
- arg: {name: input_binning, default: "1", description: "rgbd_tracker, ddso_scale (its stereo) and surfel_fusion work at the image's size divided by this (4 for 1280x1024 endoscope frames)"}
- arg: {name: network_threads, default: "1", description: "threads for each network node's inference (RAYON_NUM_THREADS; 0: one per core). Two networks share the machine: on 2 cores one thread each keeps up best"}
- arg: {name: fusion_prefix, default: "nice -n 10", description: "surfel_fusion's launch-prefix: by default it runs at a lower priority, so that when the CPU is short fusion skips frames and the depth path does not"}
- arg: {name: fusion_depth_scale_prior, default: auto, description: "surfel_fusion's depth_scale_prior (σ of each frame's log depth unit, 0 = off): auto is 0.05 in teacher mode and 0 in student mode (ADR 0028)"}
- arg: {name: respawn, default: "false", description: "restart a node that dies (after respawn_delay seconds)"}
- arg: {name: respawn_delay, default: "1.0", description: "seconds before a dead node is restarted"}
- arg: {name: log_output, default: screen, choice: [{value: screen}, {value: log}, {value: both}], description: "where the nodes' output goes"}
- let: {name: configs, value: "$(find-pkg-share metriscope)/launch_configs"}

- node:
    pkg: metriscope
    exec: kinematics
    name: kinematics
    output: $(var log_output)
    respawn: $(var respawn)
    respawn_delay: $(var respawn_delay)
    param:
    - from: $(var configs)/kinematics.params.yaml
    - {name: use_sim_time, value: $(var use_sim_time)}
- node:
    pkg: metriscope
    exec: mono_depth
    name: mono_depth
    output: $(var log_output)
    env:
    - {name: RAYON_NUM_THREADS, value: $(var network_threads)}
    respawn: $(var respawn)
    respawn_delay: $(var respawn_delay)
    param:
    - from: $(var configs)/mono_depth.params.yaml
    - {name: weights, value: $(var mono_weights)}
    - {name: use_sim_time, value: $(var use_sim_time)}
- node:
    pkg: metriscope
    exec: rgbd_tracker
    name: rgbd_tracker
    output: $(var log_output)
    respawn: $(var respawn)
    respawn_delay: $(var respawn_delay)
    param:
    - from: $(var configs)/rgbd_tracker.params.yaml
    - {name: input_binning, value: $(var input_binning)}
    - {name: use_sim_time, value: $(var use_sim_time)}
- node:
    pkg: metriscope
    exec: ddso_scale
    name: ddso_scale
    output: $(var log_output)
    respawn: $(var respawn)
    respawn_delay: $(var respawn_delay)
    param:
    - from: $(var configs)/ddso_scale.params.yaml
    # The kinematics' latency is unknown on a real arm: estimate it.
    - {name: estimate_time_offset, value: true}
    # The stereo chain matches frames at the tracker's working size.
    - {name: input_binning, value: $(var input_binning)}
    - {name: use_sim_time, value: $(var use_sim_time)}
- node:
    pkg: metriscope
    exec: metric_depth
    name: metric_depth
    output: $(var log_output)
    env:
    - {name: RAYON_NUM_THREADS, value: $(var network_threads)}
    respawn: $(var respawn)
    respawn_delay: $(var respawn_delay)
    param:
    - from: $(var configs)/metric_depth.params.yaml
    - {name: mode, value: $(var metric_mode)}
    - {name: weights, value: $(var metric_weights)}
    - {name: use_sim_time, value: $(var use_sim_time)}
- node:
    pkg: metriscope
    exec: surfel_fusion
    name: surfel_fusion
    output: $(var log_output)
    launch-prefix: $(var fusion_prefix)
    respawn: $(var respawn)
    respawn_delay: $(var respawn_delay)
    param:
    - from: $(var configs)/surfel_fusion.params.yaml
    - {name: input_binning, value: $(var input_binning)}
    # The kinematics node already gives the camera frame a parent in /tf.
    - {name: map_origin, value: kinematics}
    - {name: tf_child_frame, value: fusion_camera}
    - {name: ply_path, value: $(var ply)}
    # auto: each frame's depth unit solved for on the teacher's depth (ADR 0028), not on
    # the student's.
    - {name: depth_scale_prior, value: "$(if $(equals '$(var fusion_depth_scale_prior)' auto) $(if $(equals '$(var metric_mode)' teacher) 0.05 0.0) $(var fusion_depth_scale_prior))"}
    - {name: use_sim_time, value: $(var use_sim_time)}
- node:
    pkg: metriscope
    exec: viz
    name: viz
    if: $(or $(not-equals '$(var rrd)' '') $(or $(not-equals '$(var viewer)' '') $(var spawn_viewer)))
    output: $(var log_output)
    respawn: $(var respawn)
    respawn_delay: $(var respawn_delay)
    param:
    - {name: save, value: $(var rrd)}
    - {name: connect, value: $(var viewer)}
    - {name: spawn, value: $(var spawn_viewer)}
    - {name: image_every, value: $(var rrd_image_every)}
    - {name: use_sim_time, value: $(var use_sim_time)}
