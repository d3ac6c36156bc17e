# endpoint_adapter: robot/endpoint from a robot's standard interfaces (no DENSO bridge).
# Every parameter is declared, with its description and unit, in obb_fabric/endpoint_adapter_node.py.
endpoint_adapter:
  ros__parameters:
    # 'pose_twist' (PoseStamped + TwistStamped topics) or 'tf' (base_frame -> tool_frame)
    source: pose_twist
    # tool pose input (geometry_msgs/PoseStamped)
    pose_topic: robot/pose
    # tool velocity input (geometry_msgs/TwistStamped), optional
    twist_topic: robot/twist
    # largest gap between a pose and the twist used with it [s]
    twist_tolerance: 0.05
    # TF sampling rate (source tf) [Hz]
    rate: 125.0
    endpoint_topic: robot/endpoint
    # Frame of the published endpoint state, and the endpoint's TF frame (source tf).
    base_frame: base_link
    tool_frame: tool0
    # Shortest interval between two warnings of the same kind [s].
    warn_period: 5.0
