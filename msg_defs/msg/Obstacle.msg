# A box-shaped obstacle detected from its horizontal top surface (paper V-C3, Fig. 9).

# stamp = capture time of the cloud it was detected in; frame_id = base_link.
std_msgs/Header header
# The paper's 2D description in the robot working space (x-z plane) [m, base_link]:
# the obstacle occupies x_min <= x <= x_max, z <= z_max.
float64 x_min
float64 x_max
float64 z_max
# Axis-aligned 3D box (for the 3D scenario): min and max corners [m, base_link].
geometry_msgs/Point min_corner
geometry_msgs/Point max_corner
# Number of top-surface points the obstacle was fitted to (0 when given by hand).
uint32 point_count
