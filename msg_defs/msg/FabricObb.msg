# Oriented bounding box of the hanging fabric (paper eqs 1-6), S = (center, size, theta).
# Frame: header.frame_id (base_link). The box axes are e_f^x = (cos theta, 0, sin theta),
# e_f^y = (0, -1, 0), e_f^z = (sin theta, 0, -cos theta), all in base_link.

# stamp = capture time of the point cloud the box was computed from; frame_id = base_link.
std_msgs/Header header
# Box center p_obb, origin of the fabric frame Sigma_f [m, base_link].
geometry_msgs/Point center
# Box extent l_obb along e_f^x, e_f^y, e_f^z [m].
geometry_msgs/Vector3 size
# theta_obb = atan2(z, x) of the first principal axis signed so that z > 0, in (0, pi) [rad].
# A fabric hanging at rest has theta close to pi/2.
float64 theta
# Number of fabric points the box was computed from (after down-sampling and outlier removal).
uint32 point_count
# True when the fabric is not fully in the camera's view (excluded from training, as in the paper).
bool partial
