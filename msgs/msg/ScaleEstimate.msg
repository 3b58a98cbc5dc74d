# Metric scale of a relative depth stream: metric depth = scale * relative depth.
# Published by the ddso_scale node on /scale, from the source its scale_source names:
# ddso (the tracked translations against the robot's) or kinematic_stereo (the images
# matched along the robot's motion).
std_msgs/Header header
# ddso: this frame pair's own scale, t_robot . t_image / |t_image|^2 (NaN when the pair
# does not move). kinematic_stereo: this frame's own stereo scale (NaN when chained).
float64 raw_ratio
# ddso: filtered scale, the least-squares scale of the robot translations on the tracked
# ones over the window. kinematic_stereo: the frame's stereo scale, or the one carried to
# it from an earlier frame through the robot's motion and the two depths.
float64 scale
# ddso: number of frame pairs the filter used. kinematic_stereo: frames since the last
# stereo scale (0 on a stereo frame).
uint32 window
# Confidence in [0, 1].
float64 confidence
# False while no trustworthy estimate exists (e.g. the scope has not moved enough yet).
bool valid
