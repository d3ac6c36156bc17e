"""Launch the obb_fabric node graph on a full ROS 2 Jazzy install (`ros2 launch`).

    ros2 launch obb_fabric obb_fabric.launch.py mode:=sim|bag|live [bag:=PATH]

The nodes of each mode and the parameter files are the same as `obb-fabric bringup` uses
(obb_fabric.bringup.MODES and config/*.yaml), so both ways of starting agree.
"""

import pathlib

from ament_index_python.packages import get_package_share_directory
from launch import LaunchDescription
from launch.actions import DeclareLaunchArgument, OpaqueFunction
from launch.substitutions import LaunchConfiguration
from launch_ros.actions import Node

from obb_fabric.bringup import MODES


def _nodes(context):
    mode = LaunchConfiguration('mode').perform(context)
    if mode not in MODES:
        raise ValueError(f'mode must be one of {sorted(MODES)}, got {mode!r}')
    config = pathlib.Path(get_package_share_directory('obb_fabric')) / 'config'
    params = [str(p) for p in sorted(config.glob('*.yaml'))]
    bag = LaunchConfiguration('bag').perform(context)
    nodes = []
    for name in MODES[mode]:
        extra = [{'bag_path': bag}] if name == 'bag_player' and bag else []
        nodes.append(Node(package='obb_fabric', executable=name, name=name, output='screen',
                          parameters=params + extra))
    return nodes


def generate_launch_description():
    """Declare the mode and bag arguments and start the mode's nodes."""
    return LaunchDescription([
        DeclareLaunchArgument('mode', default_value='sim', description='sim, bag or live'),
        DeclareLaunchArgument('bag', default_value='', description='MCAP bag for mode bag'),
        OpaqueFunction(function=_nodes),
    ])
