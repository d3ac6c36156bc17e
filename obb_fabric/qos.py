"""QoS profiles shared by every node, so publishers and subscribers always match."""

from rclpy.qos import (
                       DurabilityPolicy,
                       HistoryPolicy,
                       QoSProfile,
                       ReliabilityPolicy,
                       qos_profile_sensor_data,
)

#: Camera clouds: best effort, volatile, keep last 5 (ROS sensor-data profile).
SENSOR_QOS = qos_profile_sensor_data
#: Streams a subscriber must not miss (OBBs, endpoint states): reliable, volatile, depth 100.
#: A reliable writer resends only what its history still holds: at 125 Hz depth 10 covered
#: 80 ms, and a recorder held up 0.4 s on a loaded machine lost 44 endpoint states; 100 covers
#: 0.8 s (docs/results.md, recorder).
RELIABLE_QOS = QoSProfile(depth=100, reliability=ReliabilityPolicy.RELIABLE,
                          durability=DurabilityPolicy.VOLATILE, history=HistoryPolicy.KEEP_LAST)
#: Latched state (obstacles, the current plan): reliable, transient local, depth 1.
LATCHED_QOS = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE,
                         durability=DurabilityPolicy.TRANSIENT_LOCAL,
                         history=HistoryPolicy.KEEP_LAST)
#: Name -> profile, as used in bag metadata and by the bag player.
PROFILES = {'sensor': SENSOR_QOS, 'reliable': RELIABLE_QOS, 'latched': LATCHED_QOS}
