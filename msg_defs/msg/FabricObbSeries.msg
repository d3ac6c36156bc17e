# A time series of fabric OBBs: observed or predicted along a robot endpoint trajectory.

# stamp = time the series was produced (or the start of the trajectory); frame_id = base_link.
std_msgs/Header header
# Boxes in time order; each box carries its own stamp (the time it holds for).
FabricObb[] boxes
