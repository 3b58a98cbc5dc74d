# Metric scale of a relative depth stream: metric depth = scale * relative depth.
# Published by the ddso_scale node on /scale.
std_msgs/Header header
# This frame pair's own scale, t_robot . t_image / |t_image|^2 (NaN when the pair does not
# move).
float64 raw_ratio
# Filtered scale: the least-squares scale of the robot translations on the tracked ones
# over the window.
float64 scale
# Number of frame pairs the filter used.
uint32 window
# Confidence in [0, 1].
float64 confidence
# False while no trustworthy estimate exists (e.g. the scope has not moved enough yet).
bool valid
