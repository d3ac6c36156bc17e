"""Pure-Python bring-up of the node graph, for installs without `ros2 launch`.

Starts the nodes of one mode either in this process on a MultiThreadedExecutor or as
separate OS processes (one console script each), with the same config/*.yaml as
launch/obb_fabric.launch.py. Parameter overrides are given as `node:param:=value`.
"""

import importlib
import pathlib
import signal
import subprocess
import sys
import time

from obb_fabric.ros_node import ros_args_with_defaults

#: Node name -> its class, 'module:Class'; the console script has the node's name.
NODE_CLASSES = {
    'sim_cell': 'obb_fabric_sim.sim_cell_node:SimCellNode',
    'bag_player': 'obb_fabric.bag_player_node:BagPlayerNode',
    'fabric_perception': 'obb_fabric_perception.fabric_perception_node:FabricPerceptionNode',
    'obstacle_detector': 'obb_fabric_perception.obstacle_detector_node:ObstacleDetectorNode',
    'fabric_predictor': 'obb_fabric_predictor.fabric_predictor_node:FabricPredictorNode',
    'transport_planner': 'obb_fabric_planner.transport_planner_node:TransportPlannerNode',
    'denso_bridge': 'obb_fabric_driver.denso_bridge_node:DensoBridgeNode',
}
_PIPELINE = ['fabric_perception', 'obstacle_detector', 'fabric_predictor', 'transport_planner']
#: Mode -> the nodes it starts, in start order: consumers before the source of the data, so
#: that nothing the source publishes first is lost, and the bridge after the twin's fake RC8.
#: `sim`: the digital twin drives the camera and, through the fake RC8 inside sim_cell, the
#: robot; `bag`: a recorded bag replaces camera and robot; `live`: a real camera driver and
#: the RC8 are outside this graph.
MODES = {
    'sim': [*_PIPELINE, 'sim_cell', 'denso_bridge'],
    'bag': [*_PIPELINE, 'bag_player'],
    'live': [*_PIPELINE, 'denso_bridge'],
}


def node_class(name: str):
    """Import and return the node class of node `name`."""
    module, cls = NODE_CLASSES[name].split(':')
    return getattr(importlib.import_module(module), cls)


def _override_args(overrides: list[str]) -> list[str]:
    args = []
    for item in overrides:
        args += ['-p', item]
    return args


def run_in_process(nodes: list[str], overrides: list[str] = (), duration: float | None = None):
    """Run `nodes` in this process until Ctrl-C (or `duration` seconds); return 0."""
    import rclpy
    from rclpy.executors import ExternalShutdownException, MultiThreadedExecutor

    rclpy.init(args=ros_args_with_defaults(['obb-fabric'], _override_args(overrides)))
    executor = MultiThreadedExecutor(num_threads=max(4, len(nodes)))
    started = []
    try:
        for name in nodes:
            started.append(node_class(name)())
            executor.add_node(started[-1])
        end = None if duration is None else time.monotonic() + duration
        while rclpy.ok() and (end is None or time.monotonic() < end):
            executor.spin_once(timeout_sec=0.1)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        for node in started:
            executor.remove_node(node)
            node.destroy_node()
        executor.shutdown()
        rclpy.try_shutdown()
    return 0


def run_processes(nodes: list[str], overrides: list[str] = (), duration: float | None = None):
    """Run each node as its own console-script process; stop all on Ctrl-C; return 0 or 1."""
    bindir = pathlib.Path(sys.executable).parent
    processes = []
    for name in nodes:
        own = [o for o in overrides if o.startswith(name + ':')]
        params = _override_args(o.split(':', 1)[1] for o in own)
        cmd = [str(bindir / name)] + (['--ros-args', *params] if params else [])
        processes.append(subprocess.Popen(cmd))
    end = None if duration is None else time.monotonic() + duration
    try:
        while all(p.poll() is None for p in processes):
            if end is not None and time.monotonic() > end:
                break
            time.sleep(0.2)
    except KeyboardInterrupt:
        pass
    finally:
        for p in processes:
            if p.poll() is None:
                p.send_signal(signal.SIGINT)
        for p in processes:
            try:
                p.wait(timeout=10)
            except subprocess.TimeoutExpired:
                p.kill()
    failed = [n for n, p in zip(nodes, processes, strict=True) if p.returncode not in (0, -2)]
    if failed:
        print(f'nodes exited with an error: {failed}', file=sys.stderr)
    return 1 if failed else 0
