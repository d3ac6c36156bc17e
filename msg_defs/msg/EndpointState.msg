# Robot endpoint (tool0, Sigma_e) position and velocity. Orientation is fixed during transport.

# stamp = time the state holds for; frame_id = base_link.
std_msgs/Header header
# Endpoint position [m, base_link].
geometry_msgs/Point position
# Endpoint linear velocity [m/s, base_link].
geometry_msgs/Vector3 velocity
