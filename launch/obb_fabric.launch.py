"""Launch the obb_fabric node graph on a full ROS 2 Jazzy install (`ros2 launch`).

    ros2 launch obb_fabric obb_fabric.launch.py mode:=sim|bag|live|standard [bag:=PATH]
        [namespace:=cell1] [use_sim_time:=auto|true|false]
        [remappings:='camera/points:=/camera/depth/points;robot/endpoint:=/arm/endpoint']

The nodes of each mode, the parameter files and the sim-time rule are the same as
`obb-fabric bringup` uses (obb_fabric_app.bringup.MODES, config/*.yaml, uses_sim_time), so both
ways of starting agree. Each node's parameters are passed as a dictionary, which launch_ros
applies to that node under any namespace (a file's `fabric_perception:` key would only match
/fabric_perception). In a namespace, tf2_ros's absolute /tf and /tf_static and /clock are
remapped into it, as bringup does.
"""

import pathlib

from ament_index_python.packages import get_package_share_directory
from launch import LaunchDescription
from launch.actions import DeclareLaunchArgument, OpaqueFunction
from launch.substitutions import LaunchConfiguration
from launch_ros.actions import Node

from obb_fabric.ros_node import config_parameters
from obb_fabric_app.bringup import (
    CLOCK_SOURCES,
    MODES,
    RESPAWN_DELAY,
    uses_sim_time,
)


def _nodes(context):
    arg = lambda name: LaunchConfiguration(name).perform(context)  # noqa: E731
    mode = arg('mode')
    if mode not in MODES:
        raise ValueError(f'mode must be one of {sorted(MODES)}, got {mode!r}')
    sim_time = {'auto': None, 'true': True, 'false': False}.get(arg('use_sim_time').lower())
    if sim_time is None:
        sim_time = uses_sim_time(mode)
    namespace = arg('namespace').strip('/')
    remappings = [tuple(rule.split(':=', 1)) for rule in arg('remappings').split(';')
                  if rule.strip()]
    if namespace:
        remappings += [(f'/{name}', f'/{namespace}/{name}') for name in
                       ('clock', 'tf', 'tf_static')]
    config = pathlib.Path(get_package_share_directory('obb_fabric')) / 'config'
    parameters = config_parameters(config)
    bag = arg('bag')
    nodes = []
    for name in MODES[mode]:
        params = dict(parameters.get(name, {}))
        params['use_sim_time'] = sim_time and CLOCK_SOURCES.get(mode) != name
        if name == 'bag_player' and bag:
            params['bag_path'] = bag
        # A node that dies is started again (launch logs the death and the restart), as
        # `bringup --processes` does.
        nodes.append(Node(package='obb_fabric', executable=name, name=name,
                          namespace=namespace, output='screen', parameters=[params],
                          remappings=remappings, respawn=True, respawn_delay=RESPAWN_DELAY))
    return nodes


def generate_launch_description():
    """Declare the arguments and start the mode's nodes."""
    return LaunchDescription([
        DeclareLaunchArgument('mode', default_value='sim',
                              description='sim, bag, live or standard'),
        DeclareLaunchArgument('bag', default_value='', description='MCAP bag for mode bag'),
        DeclareLaunchArgument('namespace', default_value='',
                              description='namespace of every node, e.g. cell1'),
        DeclareLaunchArgument('use_sim_time', default_value='auto',
                              description='auto (bag mode: true), true or false'),
        DeclareLaunchArgument('remappings', default_value='',
                              description="'FROM:=TO' rules for every node, separated by ';'"),
        OpaqueFunction(function=_nodes),
    ])
