"""On-demand subscriptions over real DDS: no executor runs them; take_pending hands them out."""

import os
import threading
import time

from wait_helpers import wait_until

os.environ['ROS_DOMAIN_ID'] = '138'

import rclpy  # noqa: E402
from obb_fabric_msgs.msg import EndpointState  # noqa: E402
from rclpy.executors import SingleThreadedExecutor  # noqa: E402
from rclpy.qos import QoSProfile  # noqa: E402

from obb_fabric.on_demand import on_demand_subscription, take_pending  # noqa: E402
from obb_fabric.qos import RELIABLE_QOS  # noqa: E402


def test_an_on_demand_subscription_is_read_only_when_asked_and_loses_nothing():
    rclpy.init()
    node = rclpy.create_node('on_demand_reader')
    source = rclpy.create_node('on_demand_source')
    got = []
    sub = on_demand_subscription(node, EndpointState, 'robot/endpoint',
                                 lambda m: got.append(m.header.stamp.sec),
                                 QoSProfile(depth=50, reliability=RELIABLE_QOS.reliability))
    pub = source.create_publisher(EndpointState, 'robot/endpoint', RELIABLE_QOS)
    executor = SingleThreadedExecutor()
    executor.add_node(node)
    spinner = threading.Thread(target=executor.spin, daemon=True)
    spinner.start()
    try:
        assert wait_until(lambda: pub.get_subscription_count() == 1, 10.0)
        for k in range(40):
            msg = EndpointState()
            msg.header.stamp.sec = k
            pub.publish(msg)
        time.sleep(0.5)
        assert got == []                      # the spinning executor never ran the callback
        assert wait_until(lambda: take_pending(sub) >= 0 and len(got) == 40, 5.0)
        assert got == list(range(40))         # in order, none lost within the depth
        assert take_pending(sub) == 0
        for k in range(40, 120):              # more than the depth between two reads
            msg = EndpointState()
            msg.header.stamp.sec = k
            pub.publish(msg)
        time.sleep(1.0)
        assert take_pending(sub) == 50
        assert got[40:] == list(range(70, 120))   # keep last: the newest 50
    finally:
        executor.shutdown()
        node.destroy_node()
        source.destroy_node()
        rclpy.shutdown()
