# Metric scale of a relative depth stream: metric depth = scale * relative depth.
# Published by the ddso_scale node on /scale.
std_msgs/Header header
# Latest raw ratio |t_robot| / |t_image| of one frame pair (NaN when the pair was skipped).
float64 raw_ratio
# Filtered scale: geometric mean of the accepted ratios in the window.
float64 scale
# Number of ratios the filter used.
uint32 window
# Confidence in [0, 1].
float64 confidence
# False while no trustworthy estimate exists (e.g. the scope has not moved enough yet).
bool valid
