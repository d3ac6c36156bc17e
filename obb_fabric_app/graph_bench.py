"""Benchmark `bench graph`: rates and latency of the running node graph, measured over DDS.

`obb-fabric bringup --bag BAG` runs in its own process (the bag looped at real time), by
default once with one process per node and once with all nodes in one process, and a probe
node in this one subscribes to the camera, the boxes and the predictions:

- rates [Hz] of `camera/points`, `fabric/obb` and `fabric/predicted` at the probe;
- capture -> box latency [ms]: when a box arrives at the probe, minus when the probe received
  the cloud of the same capture stamp (the cloud's transport is in neither figure);
- predictions per box: the share of boxes, after the first L of each unbroken sequence, that a
  `fabric/predicted` series with the same stamp follows; counted over the boxes the predictor
  takes (not `partial`: the fabric not fully in view, which it skips as the paper's training
  does), and, as first measured, over all boxes.
Baselines in the same run: the bag's own camera rate (what the graph should keep), and the
perception pipeline alone on the same frames in this process (`fabric_obb`, the compute floor of
the latency). The machine's load average is printed beside them.
"""

import os
import resource
import signal
import subprocess
import sys
import threading
import time
from dataclasses import dataclass, field

import numpy as np

from obb_fabric.network import apply_network_defaults
from obb_fabric.processes import stop_processes
from obb_fabric_perception.bench import recorded_frames
from obb_fabric_perception.fabric_obb import FabricObbParams, fabric_obb
from obb_fabric_predictor.rollout import WINDOW
from obb_fabric_sim.camera import CameraModel


def _stamp_ns(stamp) -> int:
    return stamp.sec * 1_000_000_000 + stamp.nanosec


@dataclass
class ProbeRecord:
    """What the probe saw: (capture stamp [ns], receive time [s, monotonic]) per message kind.

    A looped bag repeats its stamps, so arrivals are kept in order, not keyed by stamp.
    """

    clouds: list = field(default_factory=list)
    boxes: list = field(default_factory=list)
    predicted: list = field(default_factory=list)
    #: The arrivals in `boxes` of the boxes flagged partial.
    partial: list = field(default_factory=list)

    def note(self, kind: str, stamp) -> None:
        """Record the arrival of a message of `kind` with header stamp `stamp`."""
        getattr(self, kind).append((_stamp_ns(stamp), time.monotonic()))

    def note_box(self, stamp, partial: bool) -> None:
        """Record the arrival of a box, and whether it is partial."""
        self.note('boxes', stamp)
        if partial:
            self.partial.append(self.boxes[-1])


def rate(arrivals) -> float:
    """Mean rate [Hz] of arrival times [s]: (count - 1) / span."""
    times = np.sort(np.asarray([t for _, t in arrivals], dtype=float))
    return float((len(times) - 1) / (times[-1] - times[0])) if len(times) > 1 else 0.0


def _arrivals(events, stamp: int, low: float, high: float) -> list:
    """Receive times in [low, high] [s] of the events with capture stamp `stamp` [ns]."""
    return [t for s, t in events if s == stamp and low <= t <= high]


def summarize(record: ProbeRecord, window: int, period: float) -> dict:
    """Rates [Hz], capture -> box latency [ms] and the predictions per box, from a record."""
    latency = []
    for stamp, t in record.boxes:
        clouds = _arrivals(record.clouds, stamp, t - 5.0, t)   # this loop's cloud
        if clouds:
            latency.append(1e3 * (t - max(clouds)))
    partial = set(record.partial)
    due_all = _due(record.boxes, window, period)
    due = _due([b for b in record.boxes if b not in partial], window, period)
    return {
        'camera_hz': rate(record.clouds), 'obb_hz': rate(record.boxes),
        'predicted_hz': rate(record.predicted),
        'clouds': len(record.clouds), 'boxes': len(record.boxes),
        'latency_p50_ms': float(np.percentile(latency, 50)) if latency else float('nan'),
        'latency_p95_ms': float(np.percentile(latency, 95)) if latency else float('nan'),
        'predictions_due': len(due), 'predicted_of_due': _predicted(record, due),
        'partial_boxes': len(partial),
        'predictions_due_all': len(due_all), 'predicted_of_due_all': _predicted(record, due_all),
    }


def _due(boxes, window: int, period: float) -> list:
    """Return the boxes with L - 1 predecessors, each < 1.5 camera periods before the next."""
    due = []
    for i in range(window - 1, len(boxes)):
        stamps = np.array([s for s, _ in boxes[i - window + 1:i + 1]])
        gaps = np.diff(stamps) * 1e-9
        if np.all((gaps > 0) & (gaps < 1.5 * period)):
            due.append(boxes[i])
    return due


def _predicted(record: ProbeRecord, due) -> int:
    """How many of the `due` boxes a series with their stamp followed within 5 s."""
    return sum(1 for stamp, t in due if _arrivals(record.predicted, stamp, t, t + 5.0))


def offline_baseline(bag: str, frames: int = 20) -> float:
    """Median time [ms] of the perception pipeline alone on `frames` frames of `bag`."""
    picked = recorded_frames(bag, frames)
    times = []
    for cloud, pose, endpoint, boxes in picked * 2:
        start = time.perf_counter()
        fabric_obb(cloud, pose, endpoint, FabricObbParams(), boxes)
        times.append(time.perf_counter() - start)
    return 1e3 * float(np.median(times[len(picked):]))


def run_graph(bag: str, duration: float, processes: bool, extra=(), tree=None) -> dict:
    """Run `bringup --bag` (looped) for `duration` s with a probe; return `summarize`'s dict.

    processes: one process per node, else all nodes in one. tree: run the bring-up of another
    checkout of obb_fabric (its folder, e.g. `git archive` of an older commit) instead of this
    one: its packages come first on PYTHONPATH, so that its nodes, in one process or as this
    venv's console scripts, are its code (the venv's editable install is this tree).
    """
    import rclpy
    from obb_fabric_msgs.msg import FabricObb, FabricObbSeries
    from rclpy.executors import SingleThreadedExecutor
    from sensor_msgs.msg import PointCloud2

    from obb_fabric.qos import RELIABLE_QOS, SENSOR_QOS
    apply_network_defaults()   # the graph's DDS surface, so that the probe reaches it
    record = ProbeRecord()
    rclpy.init(args=[])   # not the bench's own argv (its -p rules are the graph's)
    probe = rclpy.create_node('graph_probe')
    probe.create_subscription(PointCloud2, '/camera/points',
                              lambda m: record.note('clouds', m.header.stamp), SENSOR_QOS)
    probe.create_subscription(FabricObb, '/fabric/obb',
                              lambda m: record.note_box(m.header.stamp, m.partial),
                              RELIABLE_QOS)
    probe.create_subscription(FabricObbSeries, '/fabric/predicted',
                              lambda m: record.note('predicted', m.header.stamp), RELIABLE_QOS)
    executor = SingleThreadedExecutor()
    executor.add_node(probe)
    spinner = threading.Thread(target=executor.spin, daemon=True)
    spinner.start()
    # An older checkout may predate obb_fabric_app (its CLI was obb_fabric.cli).
    cli = 'obb_fabric_app.cli' if tree is None or \
        os.path.exists(os.path.join(tree, 'obb_fabric_app', 'cli.py')) else 'obb_fabric.cli'
    program = [sys.executable, '-m', cli] if tree else \
        [str(os.path.join(os.path.dirname(sys.executable), 'obb-fabric'))]
    command = [*program, 'bringup', '--bag', os.path.abspath(bag),
               '--duration', str(duration + 15.0),
               '-p', 'bag_player:loop:=true', '-p', 'bag_player:delay:=8.0', *extra]
    if processes:
        command.append('--processes')
    elif tree is None or _knows_in_process(tree):   # older trees ran in one process by default
        command.append('--in-process')
    env = dict(os.environ)
    if tree:
        env['PYTHONPATH'] = os.pathsep.join([os.path.abspath(tree),
                                             *filter(None, [env.get('PYTHONPATH')])])
    cpu_before = _children_cpu()
    graph = subprocess.Popen(command, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                             cwd=tree, env=env)
    try:
        deadline = time.monotonic() + 60.0
        while not record.clouds and time.monotonic() < deadline and graph.poll() is None:
            time.sleep(0.1)
        time.sleep(duration)
    finally:
        stop_processes([graph], signal.SIGINT, timeout=30)
        executor.shutdown()
        probe.destroy_node()
        rclpy.try_shutdown()
    figures = summarize(record, WINDOW, 1.0 / CameraModel().rate)
    figures['graph_cpu_s'] = _children_cpu() - cpu_before
    return figures


def _children_cpu() -> float:
    """CPU time [s, user + system] of this process's finished children and theirs."""
    usage = resource.getrusage(resource.RUSAGE_CHILDREN)
    return usage.ru_utime + usage.ru_stime


def _knows_in_process(tree: str) -> bool:
    """Whether the bring-up of checkout `tree` has `--in-process` (else it runs in one)."""
    try:
        with open(os.path.join(tree, 'obb_fabric_app', 'cli_verbs.py')) as verbs:
            return "'--in-process'" in verbs.read()
    except FileNotFoundError:
        return False


def _print(figures: dict, bag_hz: float, baseline_ms: float) -> None:
    print(f'camera/points   {figures["camera_hz"]:6.2f} Hz   (the bag: {bag_hz:.2f} Hz; '
          f'ratio {figures["camera_hz"] / bag_hz:.2f})')
    print(f'fabric/obb      {figures["obb_hz"]:6.2f} Hz   ({figures["boxes"]} boxes of '
          f'{figures["clouds"]} clouds; ratio to the bag {figures["obb_hz"] / bag_hz:.2f})')
    print(f'capture -> box  p50 {figures["latency_p50_ms"]:6.1f} ms, p95 '
          f'{figures["latency_p95_ms"]:6.1f} ms   (pipeline alone, same frames: '
          f'{baseline_ms:.1f} ms; p50 ratio {figures["latency_p50_ms"] / baseline_ms:.2f})')
    print(f'fabric/predicted {figures["predicted_hz"]:5.2f} Hz   '
          f'({figures["predicted_of_due"]} of {figures["predictions_due"]} non-partial boxes '
          f'with L before them got a prediction; {figures["partial_boxes"]} boxes partial; '
          f'counting all boxes: {figures["predicted_of_due_all"]} of '
          f'{figures["predictions_due_all"]})')
    print(f'graph CPU       {figures["graph_cpu_s"]:6.1f} s   (all its processes, start-up '
          'included)')


def run(bag: str, duration: float = 20.0, ways=(True, False), params=(),
        baseline_tree=None) -> int:
    """Print the graph's figures beside their baselines, for each way of running it; return 0.

    ways: for each entry, one run: True = one process per node (bringup's default), False =
    all nodes in one process (`bringup --in-process`). params: 'NODE:NAME:=VALUE' overrides
    of the graph's parameters. baseline_tree: also measure the graph of another checkout
    (e.g. an older commit) the same way, right after each.
    """
    from obb_fabric.bag import BagReader
    baseline_ms = offline_baseline(bag)
    times = [t for _, _, t in BagReader(bag).messages(['/camera/points'])]
    bag_hz = (len(times) - 1) / ((times[-1] - times[0]) * 1e-9)
    extra_args = [a for p in params for a in ('-p', p)]
    extra = f' ({", ".join(params)})' if params else ''
    print(f'bench graph: bringup --bag {bag} at real time, looped, {duration:.0f} s per run'
          f'{extra}; {os.cpu_count()} cores')
    for processes in ways:
        how = 'one process per node' if processes else 'all nodes in one process'
        for tree in [None, baseline_tree] if baseline_tree else [None]:
            load_before = os.getloadavg()[0]
            figures = run_graph(bag, duration, processes, extra_args, tree)
            print(f'{how}, {"this tree" if tree is None else "baseline " + tree}: load '
                  f'average before {load_before:.2f}, after {os.getloadavg()[0]:.2f}')
            _print(figures, bag_hz, baseline_ms)
    return 0
