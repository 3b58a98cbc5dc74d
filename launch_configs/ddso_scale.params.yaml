# Parameters of the ddso_scale node (ROS 2 params-file layout).
/ddso_scale:
  ros__parameters:
    # online: causal estimate per frame; offline: centred window, published at the end.
    mode: online
    # What /scale carries. kinematic_stereo (shipped since ADR 0026): each frame's own
    # scale from /camera/image_raw, /camera/camera_info and depth_topic, matched along the
    # kinematic motion (stereo_* and chain_step below); the tracked poses then serve only
    # the time offset (README, ADR 0017). On nine fresh test blocks, each scored once, it
    # put 38 of 72 sequences within 3 % against DDSO's 22 (per frame 28 against 13).
    # ddso: the tracked translations against the kinematic ones (the settings below down
    # to outlier_sigmas); it needs no images.
    scale_source: kinematic_stereo
    # Frame pairs in the sliding window (N), the fewest for a valid estimate, and the largest
    # relative standard error of a valid estimate.
    window: 40
    min_pairs: 15
    max_relative_error: 0.02
    # The window's scale: energy_ratio (noise-corrected sum of squared norms) or regression.
    estimator: energy_ratio
    # How pairs are chosen (never by the noisy kinematics). tracked_motion, for depth from
    # mono_depth: from the latest earlier frame whose tracked translation, at the current
    # scale, is at least min_translation (m), at most max_span frames back (baseline_frames
    # back before any estimate). fixed, for sensor or ground-truth depth: baseline_frames
    # back.
    pairing: tracked_motion
    min_translation: 0.003
    max_span: 25
    baseline_frames: 10
    # No pair spans a tracking gap: tracked stamps further apart than this many frame
    # periods (after max_failures failures in a row rgbd_tracker restarts from its last good
    # pose). Keep it below rgbd_tracker's max_failures + 1.
    max_gap_frames: 3.0
    # Each pair's rotation from the kinematics, the tracked rotation's difference moved into
    # the tracked translation at the median depth of depth_topic (the tracker's depth input):
    # the scale then no longer follows a wrong relief of the depth (README, ADR 0014, 0015).
    rotation_correction: true
    depth_topic: /depth/relative
    # Pairs whose tracked roll (about the optical axis) disagrees with the kinematic roll by
    # more than this (rad) come from a failed track and are left out; 0 keeps every pair.
    max_roll_disagreement: 0.01
    # The kinematic rotation is averaged over this half-width (s) against the arm's jitter.
    rotation_mean: 0.05
    # Pairs whose norm residual exceeds this many robust sigmas are outliers.
    outlier_sigmas: 3.0
    # Kinematics-to-video offset (s, added to image stamps), or estimate it: from the
    # rotation, or, where the tracked rotation does not follow the kinematic one (face-on
    # views), from the image motion at depth_topic's median depth (README, ADR 0019).
    time_offset: 0.0
    estimate_time_offset: false
    max_time_offset: 0.2
    offset_warmup: 60
    frame_id: camera_optical_frame
    # kinematic_stereo: stereo is tried on every stereo_every-th frame against the earlier
    # frame, at most stereo_lookback back and stereo_min_baseline (m) away by the
    # kinematics averaged over ±kinematic_smoothing samples, that moves the image most
    # (stereo_reference_rule most_motion; oldest: the oldest of them), and at least
    # stereo_reference_spacing frames after the last stereo frame's reference, so that
    # stereo frames do not share one reference's jitter (0: any). With
    # stereo_whole_window a stereo frame and its reference need the whole smoothing
    # window (at the start of the kinematics it shrinks to one raw sample; ADR 0018);
    # the other frames (and stereo frames without parallax) take the scale of an earlier
    # frame carried through the motion and the two depths: with chain_link fixed_step the
    # frame chain_step back (keep stereo_every and chain_step without a common factor),
    # with latest_stereo the latest stereo frame within chain_step, with
    # fixed_step_or_nearest the frame chain_step back where it has a scale, else the
    # newest frame with one within chain_step (a scale on 86 % of the tuning scenes'
    # frames against 76 %, but each frame a little further from its own truth; ADR
    # 0025), with recent_mean the mean log scale of every frame within chain_step that
    # has one, each carried through its own link (fixed_step's chain_step interleaved
    # chains each carry their own stereo frame's error, so the scale jumps a few % from
    # frame to frame: 3.0 % median on the tuning scenes, 0.1 % with recent_mean, which
    # was less accurate per frame; ADR 0027). Specular highlights
    # (any channel ≥ highlight_threshold, dilated by highlight_dilation px) are not
    # matched. input_binning: 1280×1024 frames are matched at 320×256 with 4. Frames wait
    # for the time offset at most max_waiting_frames (300 online, 2000 offline when not
    # set; 0.75 MB a frame at 320×256). Chosen on tuning scenes: ADR 0017, 0018.
    stereo_every: 3
    stereo_lookback: 45
    stereo_min_baseline: 0.003
    kinematic_smoothing: 5
    stereo_whole_window: true
    stereo_reference_spacing: 3
    stereo_reference_rule: most_motion
    # With a margin above 0 (s), a candidate reference is also read with the time offset
    # that much earlier and later, and refused when its baseline changes by more than
    # stereo_reference_max_offset_error of itself: a stopped frame matched against one
    # from while the scope moved reads a scale that follows the offset's error. 0: off;
    # 0.01 with 0.02 gave a scale on fewer frames and was no more accurate on a fresh
    # block (ADR 0020).
    stereo_reference_offset_margin: 0.0
    stereo_reference_max_offset_error: 0.02
    # A stereo reference's baseline over the time between the two frames must be at least
    # this (m/s; 0: any): the kinematics' drift is a share of a baseline of its velocity
    # over the scope's. 0.005 put the chain's worst tuning scene from 9.9 to 6.4 % but left
    # slow scenes without a scale (ADR 0021), so it is off.
    stereo_min_reference_speed: 0.0
    chain_step: 5
    chain_link: fixed_step
    highlight_threshold: 245
    highlight_dilation: 2
    # A stereo frame searches only within this factor of the previous frame's scale and
    # skips its coarse pass (0: off, a search of its own). 1.25 costs 28–35 ms a frame
    # instead of 63–85 (one core, true depth): it keeps up with 25 fps online. On the
    # tuning scenes it put 19 of 34 sequences within 3 % against 21, 17 per frame against
    # 15; deep views lose pixels whose scale lies outside the window (ADR 0017).
    stereo_prior_range: 0.0
    # How a stereo frame's scale is read from its matched pixels: a least-squares model of
    # log(metric / relative depth) over them, then the frame's median metric over median
    # relative depth. line: linear in log relative depth (a relief too flat or too
    # steep); plane: also linear in the image position; quadratic: also x², xy, y² (the
    # network's error varies over the image, and the textured pixels that match do not
    # sample it evenly). stereo_position_ridge: the position terms' ridge per pixel.
    # Chosen on tuning scenes: ADR 0022.
    stereo_scale_model: quadratic
    stereo_position_ridge: 0.01
    # With a window above 0 (frames), a frame's scale is the median of the scales of the
    # stereo frames that far back, each carried to it through links of chain_step and
    # stereo_every frames (the fewest links), instead of the one scale its link carries.
    # 0: off. On tuning scenes a vote over the whole sequence put 20 sequences of 34
    # within 3 % against 18, but each frame was further off its true scale than with the
    # latest stereo frame's alone (rms over scenes 3.25 against 2.77 %; ADR 0023).
    stereo_vote_window: 0
    # With stereo_filter: true, each frame's log scale is a Kalman filter's along its
    # chain of chain_step links (chain_link must be fixed_step): the frame chain_step
    # back carries its filtered scale through the link, with variance growing by
    # stereo_filter_link² a link, and a stereo frame's own scale updates it with variance
    # (jitter / b)² + (drift · dt / b)² + floor², b its smoothed kinematic baseline (m)
    # and dt the time to its reference (s): short and slow baselines move it less
    # (stereo_vote_window must be 0). The four numbers were read off the tuning scenes'
    # stereo errors by baseline (ADR 0023). Off: it passed its rule on the tuning scenes
    # and failed it on a fresh block, one sequence fewer within 3 % (ADR 0024).
    stereo_filter: false
    stereo_filter_jitter: 0.00018
    stereo_filter_drift: 0.00022
    stereo_filter_floor: 0.01
    stereo_filter_link: 0.01
    input_binning: 1
