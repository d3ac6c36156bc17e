"""The graph's DDS network surface: this machine only, unless configured otherwise.

By default every obb_fabric process uses config/fastdds_localhost.xml: Fast DDS over shared
memory and UDP bound to 127.0.0.1 only, so no other host can discover or reach any node (in
particular nobody on the LAN can send `execute_trajectory`), while processes on this machine
discover the graph as usual. Other hosts only when asked
for, with the standard ROS 2 settings: ROS_AUTOMATIC_DISCOVERY_RANGE=SUBNET (or SYSTEM_DEFAULT),
ROS_STATIC_PEERS, or an own Fast DDS profile in FASTRTPS_DEFAULT_PROFILES_FILE. A non-Fast-DDS
middleware gets ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST instead. No rclpy import.
"""

import os

from obb_fabric.paths import config_dir

#: Settings that mean "the user configured the network": then nothing is changed.
USER_SETTINGS = ('FASTRTPS_DEFAULT_PROFILES_FILE', 'FASTDDS_DEFAULT_PROFILES_FILE',
                 'ROS_AUTOMATIC_DISCOVERY_RANGE', 'ROS_STATIC_PEERS', 'FASTDDS_BUILTIN_TRANSPORTS')
PROFILE_NAME = 'fastdds_localhost.xml'


def localhost_profile():
    """Return the path of the shipped loopback-only Fast DDS profile."""
    return config_dir() / PROFILE_NAME


def apply_network_defaults(env=None) -> str:
    """Set the default network surface in `env` (os.environ) unless the user set one.

    Must run before rclpy.init (DDS reads it when the first participant is created); child
    processes inherit it. Returns a one-line description of the surface in force.
    """
    env = os.environ if env is None else env
    configured = [name for name in USER_SETTINGS if env.get(name)]
    if configured:
        return 'as configured by ' + ', '.join(f'{n}={env[n]}' for n in configured)
    if env.get('RMW_IMPLEMENTATION', 'rmw_fastrtps_cpp') == 'rmw_fastrtps_cpp':
        env['FASTRTPS_DEFAULT_PROFILES_FILE'] = str(localhost_profile())
        return f'this machine only (shared memory and loopback UDP, {localhost_profile()})'
    env['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
    return 'this machine only (ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST)'
