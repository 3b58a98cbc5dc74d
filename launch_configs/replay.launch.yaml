# The metriscope node graph over a recorded bag: the bag is played with /clock, every node
# runs live over DDS (loopback only unless ROS_AUTOMATIC_DISCOVERY_RANGE says otherwise),
# the contract outputs are recorded, and the launch ends by itself once the bag has played
# and every node has flushed (metriscope launch stops processes in launch order: the
# player, the nodes upstream first, the recorder last).
#   metriscope launch launch_configs/replay.launch.yaml bag:=bags/sim_abdomen_s11.mcap \
#     record:=out/graph.mcap [rrd:=out/graph.rrd] [metric_mode:=teacher] [rate:=0.5]
# Uses only standard ROS 2 launch tags.
launch:
- arg: {name: bag, description: "the bag to play (its /camera/image_raw, /camera/camera_info, /joint_states)"}
- arg: {name: record, default: "", description: "record every contract output to this MCAP (empty: no recording)"}
- arg: {name: metric_mode, default: student, choice: [{value: student}, {value: teacher}], description: "metric_depth's mode"}
- arg: {name: rate, default: "1.0", description: "playback speed factor"}
- arg: {name: start_delay, default: "3.0", description: "seconds between starting the nodes and playing (discovery, weights loading)"}
- arg: {name: linger, default: "3.0", description: "seconds the player waits after the last message before the graph is stopped (lets the nodes finish)"}
- arg: {name: use_sim_time, default: "true", description: "nodes follow the bag's /clock"}
- arg: {name: mono_weights, default: "$(find-pkg-share metriscope)/weights/mono_depth_sim.safetensors"}
- arg: {name: metric_weights, default: "$(find-pkg-share metriscope)/weights/metric_depth_sim.safetensors"}
- arg: {name: ply, default: "", description: "surfel_fusion's final map as PLY (empty: none)"}
- arg: {name: rrd, default: "", description: "save a rerun recording (the viz node) to this .rrd (empty: none)"}
- arg: {name: viewer, default: "", description: "stream to the rerun viewer at this address (empty: none)"}
- arg: {name: spawn_viewer, default: "false", description: "start a rerun viewer and stream to it"}
- arg: {name: rrd_image_every, default: "1", description: "log every n-th image and depth image to rerun"}
- arg: {name: input_binning, default: "1", description: "rgbd_tracker, ddso_scale (its stereo) and surfel_fusion work at the image's size divided by this (4 for 1280x1024)"}
- arg: {name: network_threads, default: "1", description: "inference threads of each network node (0: one per core)"}
- arg: {name: fusion_prefix, default: "nice -n 10", description: "surfel_fusion's launch-prefix (default: a lower priority, so that fusion is the node that skips frames)"}
- arg: {name: fusion_depth_scale_prior, default: auto, description: "surfel_fusion's depth_scale_prior: auto is 0.05 in teacher mode, 0 in student mode"}
- arg: {name: respawn, default: "false", description: "restart a node that dies"}
- arg: {name: log_output, default: screen, choice: [{value: screen}, {value: log}, {value: both}]}

# The source first: when it has played the bag, the launch stops the rest in order.
- executable:
    name: player
    cmd: >-
      metriscope bag play $(var bag) --clock --rate $(var rate) --delay $(var start_delay)
      --linger $(var linger) --topics /camera/image_raw /camera/camera_info /joint_states
    output: $(var log_output)
    on_exit: shutdown

- include:
    file: $(dirname)/live.launch.yaml
    arg:
    - {name: metric_mode, value: $(var metric_mode)}
    - {name: use_sim_time, value: $(var use_sim_time)}
    - {name: mono_weights, value: $(var mono_weights)}
    - {name: metric_weights, value: $(var metric_weights)}
    - {name: ply, value: $(var ply)}
    - {name: rrd, value: $(var rrd)}
    - {name: viewer, value: $(var viewer)}
    - {name: spawn_viewer, value: $(var spawn_viewer)}
    - {name: rrd_image_every, value: $(var rrd_image_every)}
    - {name: input_binning, value: $(var input_binning)}
    - {name: network_threads, value: $(var network_threads)}
    - {name: fusion_prefix, value: $(var fusion_prefix)}
    - {name: fusion_depth_scale_prior, value: $(var fusion_depth_scale_prior)}
    - {name: respawn, value: $(var respawn)}
    - {name: log_output, value: $(var log_output)}

# Last, so that it is stopped last and keeps what the nodes publish as they stop. The
# played /camera/camera_info is recorded too: its arrival times each frame's input, from
# which `metriscope eval graph` measures the latency of every output.
- executable:
    name: recorder
    if: $(not-equals '$(var record)' '')
    cmd: >-
      metriscope bag record -o $(var record) /camera/camera_info
      /tf /tf_static /kinematics/camera_pose /depth/relative /tracker/pose
      /tracker/pose_with_highlights /scale /metric_depth /surfel_cloud /fusion/pose
    output: $(var log_output)
