# A robot endpoint trajectory from start to goal through a control point (paper IV-A):
# two quintic polynomials joined at the control point, sampled in time.

# stamp = time the plan was made; frame_id = base_link.
std_msgs/Header header
# Start p_s, control point p_c and goal p_g [m, base_link].
geometry_msgs/Point start
geometry_msgs/Point control
geometry_msgs/Point goal
# Endpoint velocity at the control point v_c = (v_c^x, 0, 0) [m/s, base_link].
geometry_msgs/Vector3 control_velocity
# Samples, all of the same length: time since the trajectory's start [s], endpoint
# position [m], velocity [m/s] and acceleration [m/s^2], all in base_link.
float64[] time_from_start
geometry_msgs/Point[] positions
geometry_msgs/Vector3[] velocities
geometry_msgs/Vector3[] accelerations
# Length of the endpoint path [m].
float64 path_length
# Predicted minimum distance between the fabric OBBs and the obstacle(s) [m] (+inf: no obstacle).
float64 predicted_min_distance
# Safety margin d*_min the plan was selected with [m].
float64 clearance_threshold
# Predicted fabric OBBs along the trajectory (stamps = header.stamp + time from start).
FabricObbSeries predicted
