"""Pure-Python bring-up of the node graph, for installs without `ros2 launch`.

Starts the nodes of one mode as separate OS processes (one console script each, the default
of `obb-fabric bringup`, as `ros2 launch` runs them) or in this process (an executor and a
thread per node: `--in-process`, the demo, tests), with the same config/*.yaml as
launch/obb_fabric.launch.py. Parameter overrides are given as `node:param:=value`.
"""

import atexit
import importlib
import pathlib
import signal
import subprocess
import sys
import tempfile
import threading
import time

import yaml

from obb_fabric.processes import stop_processes
from obb_fabric.ros_node import config_parameters, ros_args_with_defaults
from obb_fabric_driver.bridge_params import BridgeParams

#: Node name -> its class, 'module:Class'; the console script has the node's name.
NODE_CLASSES = {
    'sim_cell': 'obb_fabric_sim.sim_cell_node:SimCellNode',
    'bag_player': 'obb_fabric.bag_player_node:BagPlayerNode',
    'fabric_perception': 'obb_fabric_perception.fabric_perception_node:FabricPerceptionNode',
    'obstacle_detector': 'obb_fabric_perception.obstacle_detector_node:ObstacleDetectorNode',
    'fabric_predictor': 'obb_fabric_predictor.fabric_predictor_node:FabricPredictorNode',
    'transport_planner': 'obb_fabric_planner.transport_planner_node:TransportPlannerNode',
    'motion_monitor': 'obb_fabric_planner.motion_monitor_node:MotionMonitorNode',
    'denso_bridge': 'obb_fabric_driver.denso_bridge_node:DensoBridgeNode',
    'endpoint_adapter': 'obb_fabric.endpoint_adapter_node:EndpointAdapterNode',
}
_PIPELINE = ['fabric_perception', 'obstacle_detector', 'fabric_predictor', 'transport_planner']
#: Mode -> the nodes it starts, in start order: consumers before the source of the data, so
#: that nothing the source publishes first is lost, and the bridge after the twin's fake RC8.
#: `sim`: the digital twin drives the camera and, through the fake RC8 inside sim_cell, the
#: robot; `bag`: a recorded bag replaces camera and robot; `live`: a real camera driver and
#: the RC8 are outside this graph (the motion monitor, issue 15, runs where the bridge does:
#: it splices into the bridge's stream); `standard`: a real camera driver and a robot that is not
#: DENSO's, whose standard state topics or TF the endpoint adapter turns into robot/endpoint.
MODES = {
    'sim': [*_PIPELINE, 'motion_monitor', 'sim_cell', 'denso_bridge'],
    'bag': [*_PIPELINE, 'bag_player'],
    'live': [*_PIPELINE, 'motion_monitor', 'denso_bridge'],
    'standard': [*_PIPELINE, 'endpoint_adapter'],
}


#: Parameter overrides of mode `sim`. The twin's fake RC8 runs its 8 ms cycle on simulation
#: time in the same Python process as the cloth physics, the ray casting and the other nodes
#: (a real RC8 cycles in hardware, beside a real-time host). On 2 loaded cores one physics step
#: can take hundreds of ms and the bridge's thread can be held up as long. So in the twin the
#: controller cycles in lockstep with the bridge (each tick waits up to 1 s for its pose), the
#: fake tolerates 30 empty cycles, and the bridge waits 5 s for a reply instead of the real
#: RC8's strict 8 ms and 50 ms: a pause only pauses the simulated cell, never the motion in it.
#: Lockstep needs the bridge synchronous (a buffered bridge paces itself on wall time, ahead of
#: a twin slower than real time); a cell's bridge streams buffered (docs/driver.md), so the
#: monitor's splice margin drops to the synchronous bridge's (BridgeParams.splice_margin).
#: config/denso_bridge.yaml keeps the real limits.
SIM_OVERRIDES = ['sim_cell:endpoint_source:=fake_rc8', 'sim_cell:publish_endpoint:=false',
                 'sim_cell:fake_rc8_max_empty_cycles:=30',
                 'sim_cell:fake_rc8_lockstep_timeout:=1.0', 'denso_bridge:cycle_timeout:=5.0',
                 'denso_bridge:stream_mode:=sync', 'motion_monitor:splice_margin:='
                 f"{BridgeParams(stream_mode='sync').splice_margin()}"]


#: Nodes that block in a callback on another callback of theirs (an action or service call).
MULTITHREADED = {'transport_planner', 'denso_bridge', 'motion_monitor'}

#: GIL switch interval of the in-process graph [s] (CPython's default is 5 ms). Each numpy
#: or torch call and each executor wait lets the lock go; with a core free (a quiet machine)
#: another node's thread takes it at once, and the caller waits up to the whole interval to
#: get it back, many times per frame. With 5 ms the one-process graph kept 3-11 of the
#: camera's 13 Hz on a quiet machine, with 0.5 ms all of it (docs/results.md, "The running
#: graph"); under others' load the free core, and so the effect, was rare. Set by
#: `bringup --in-process` only: the demo (main_job) with it failed to find the planner's
#: action server within 10 s in 2 of 4 runs of test_end_to_end, 0 of 5 without (too few to
#: name the cause, not reproduced with the planner alone), so NodeThreads leaves it alone.
SWITCH_INTERVAL = 0.0005


def node_class(name: str):
    """Import and return the node class of node `name`."""
    module, cls = NODE_CLASSES[name].split(':')
    return getattr(importlib.import_module(module), cls)


#: The node of each mode that publishes /clock (sim_cell only with publish_clock).
CLOCK_SOURCES = {'bag': 'bag_player', 'sim': 'sim_cell'}


def override_args(overrides) -> list[str]:
    """Return ROS arguments `-p NODE:NAME:=VALUE ...` for overrides 'NODE:NAME:=VALUE'."""
    args = []
    for item in overrides:
        args += ['-p', item]
    return args


def uses_sim_time(mode: str, overrides=()) -> bool:
    """Return whether the graph of `mode` runs on /clock.

    Bag mode always (the player publishes the bag's time), sim mode when the twin publishes
    /clock (`sim_cell:publish_clock:=true`).
    """
    if mode == 'bag':
        return True
    return mode == 'sim' and any(o.replace(' ', '').lower() == 'sim_cell:publish_clock:=true'
                                 for o in overrides)


def graph_args(mode: str, namespace: str = '', use_sim_time: bool | None = None,
               remaps=(), overrides=()) -> list[str]:
    """Return the ROS arguments every node of a graph shares.

    namespace: all nodes (and so every relative topic, service and action name) under it;
    /clock and tf2_ros's absolute /tf, /tf_static are remapped into it, so that two cells
    side by side do not share a clock or a TF tree. use_sim_time: None = `uses_sim_time`;
    the mode's clock source itself keeps the wall clock. remaps: 'FROM:=TO' rules.
    """
    if use_sim_time is None:
        use_sim_time = uses_sim_time(mode, overrides)
    own = [f'{CLOCK_SOURCES[mode]}:use_sim_time:=false'] \
        if use_sim_time and mode in CLOCK_SOURCES else []
    args = ['-p', 'use_sim_time:=true'] if use_sim_time else []
    if namespace:
        ns = '/' + namespace.strip('/')
        args += ['-r', f'__ns:={ns}', '-r', f'/clock:={ns}/clock',
                 '-r', f'/tf:={ns}/tf', '-r', f'/tf_static:={ns}/tf_static',
                 '--params-file', str(namespaced_parameters(ns, [*overrides, *own]))]
    else:
        args += override_args(own)   # after the global rule: a node's own rule wins
    for rule in remaps:
        if ':=' not in rule:
            raise ValueError(f'remapping {rule!r} is not FROM:=TO')
        args += ['-r', rule]
    return args


def namespaced_parameters(ns: str, overrides=()) -> pathlib.Path:
    """Write config/*.yaml and `overrides` keyed by each node's full name in `ns`; return it.

    A parameter file's `fabric_perception:` and a `-p fabric_perception:...` rule name only
    the node /fabric_perception (rcl matches the full name, and a `-p` rule cannot hold a
    namespace), so a namespaced graph gets its parameters from this file instead. The file
    is removed when this process exits (its nodes, in-process or child processes, read it when
    they start, a respawned one again).
    """
    nodes = config_parameters()
    for item in overrides:
        name, rest = item.split(':', 1)
        key, value = rest.split(':=', 1)
        nodes.setdefault(name, {})[key] = yaml.safe_load(value)
    content = {f'{ns}/{name}': {'ros__parameters': values} for name, values in nodes.items()}
    handle = tempfile.NamedTemporaryFile('w', prefix='obb_fabric_params_', suffix='.yaml',
                                         delete=False)
    with handle:
        yaml.safe_dump(content, handle)
    path = pathlib.Path(handle.name)
    atexit.register(path.unlink, missing_ok=True)
    return path


class NodeThreads:
    """Spin each node on its own executor and thread, in this process.

    One shared MultiThreadedExecutor starved the twin's 125 Hz timer whenever another node
    in the pool had work (rclpy 7.1: the sim fell to a fifth of real time with a single
    subscriber beside it); an executor per node keeps every node's callbacks on its own
    thread, as separate processes would, while DDS still carries all traffic. A node that
    waits on an action or service inside a callback gets a two-thread executor (its own
    MultiThreadedExecutor costs the rest a fifth of their rate, so only those get one).
    """

    def __init__(self):
        """Start with no node."""
        self.nodes, self._executors, self._threads = [], [], []

    def add(self, node, multithreaded: bool = False):
        """Start spinning `node`; return it."""
        from rclpy.executors import MultiThreadedExecutor, SingleThreadedExecutor
        executor = MultiThreadedExecutor(num_threads=2) if multithreaded else \
            SingleThreadedExecutor()
        executor.add_node(node)
        thread = threading.Thread(target=executor.spin, daemon=True, name=node.get_name())
        thread.start()
        self.nodes.append(node)
        self._executors.append(executor)
        self._threads.append(thread)
        return node

    def stop(self):
        """Stop the executors, then destroy the nodes, the last started first."""
        for executor in self._executors:
            executor.shutdown(timeout_sec=2.0)
        for thread in self._threads:
            thread.join(timeout=2.0)
        for node in reversed(self.nodes):   # e.g. the bridge lets go of the RC8 before the twin
            node.destroy_node()
        self.nodes, self._executors, self._threads = [], [], []


def run_in_process(nodes: list[str], overrides: list[str] = (), duration: float | None = None,
                   shared: list[str] = ()):
    """Run `nodes` in this process until Ctrl-C (or `duration` seconds); return 0.

    shared: ROS arguments of every node (`graph_args`). The nodes share this process's GIL:
    its switch interval is set to SWITCH_INTERVAL.
    """
    import rclpy
    sys.setswitchinterval(SWITCH_INTERVAL)

    rclpy.init(args=ros_args_with_defaults(['obb-fabric'],
                                           [*shared, *override_args(overrides)]))
    threads = NodeThreads()
    try:
        for name in nodes:
            threads.add(node_class(name)(), name in MULTITHREADED)
        end = None if duration is None else time.monotonic() + duration
        while rclpy.ok() and (end is None or time.monotonic() < end):
            time.sleep(0.1)
    except KeyboardInterrupt:
        pass
    finally:
        threads.stop()
        rclpy.try_shutdown()
    return 0


#: `bringup --processes`: wait before starting a node that died again [s], and how often a
#: node is started again before the bring-up gives up on it (and stops the graph).
RESPAWN_DELAY = 1.0
MAX_RESPAWNS = 5


def run_processes(nodes: list[str], overrides: list[str] = (), duration: float | None = None,
                  shared: list[str] = (), respawn_delay: float = RESPAWN_DELAY,
                  max_respawns: int = MAX_RESPAWNS):
    """Run each node as its own console-script process; stop all on Ctrl-C/SIGTERM; return 0/1.

    shared: ROS arguments of every node (`graph_args`). A node that exits on its own is
    started again after `respawn_delay` s, logged on stderr, up to `max_respawns` times; then
    the graph is stopped and 1 returned.
    """
    bindir = pathlib.Path(sys.executable).parent
    commands = {}
    for name in nodes:
        own = [o for o in overrides if o.startswith(name + ':')]
        params = [*shared, *override_args(o.split(':', 1)[1] for o in own)]
        commands[name] = [str(bindir / name)] + (['--ros-args', *params] if params else [])
    processes = {name: subprocess.Popen(commands[name]) for name in nodes}
    # Ctrl-C and SIGTERM (a supervisor, `kill`) stop the graph: nodes stopped, files gone. The
    # handlers only set a flag: a KeyboardInterrupt raised inside Popen.poll() can leave its
    # wait lock held, and the stop's wait() then hangs (a clean-clone CI run).
    stop = threading.Event()
    previous = {}
    if threading.current_thread() is threading.main_thread():
        previous = {sig: signal.signal(sig, lambda signum, frame: stop.set())
                    for sig in (signal.SIGINT, signal.SIGTERM)}
    respawns = dict.fromkeys(nodes, 0)
    given_up = []
    end = None if duration is None else time.monotonic() + duration
    try:
        while not given_up and not stop.is_set() and (end is None or time.monotonic() < end):
            for name, process in processes.items():
                code = process.poll()
                if code is None:
                    continue
                if respawns[name] >= max_respawns:
                    print(f'bringup: {name} exited with code {code} after {respawns[name]} '
                          'respawns; giving up, stopping the graph', file=sys.stderr, flush=True)
                    given_up.append(name)
                    break
                respawns[name] += 1
                print(f'bringup: {name} exited with code {code}; respawning in '
                      f'{respawn_delay:g} s ({respawns[name]} of {max_respawns})',
                      file=sys.stderr, flush=True)
                if stop.wait(respawn_delay):
                    break
                processes[name] = subprocess.Popen(commands[name])
            stop.wait(0.2)
    finally:
        for sig, handler in previous.items():
            signal.signal(sig, handler)
        # Errors are the exits seen before the stop: a node that the stop's SIGINT interrupts
        # (even inside an import, with a traceback and code 1) is not a failed node.
        crashed = [n for n, p in processes.items()
                   if n not in given_up and p.poll() is not None and p.returncode not in (0, -2)]
        stop_processes(processes.values(), signal.SIGINT, timeout=10)
    failed = given_up + crashed
    if failed:
        print(f'nodes exited with an error: {failed}', file=sys.stderr)
    return 1 if failed else 0
