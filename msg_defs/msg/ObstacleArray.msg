# All obstacles detected in one camera frame (latched: published transient local).

# stamp = capture time of the cloud; frame_id = base_link.
std_msgs/Header header
Obstacle[] obstacles
