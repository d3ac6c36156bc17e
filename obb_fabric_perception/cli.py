"""Verbs of obb_fabric_perception for the `obb-fabric` CLI.

obb-fabric perceive BAG [--json] [--truth] [--obstacles detect|truth|none] [--fabric NAME]
obb-fabric obstacles BAG [--json] [--frames N]
obb-fabric bench perception [--frames N] [--naive-frames N] [--bag BAG] [--json]
"""

import json

from obb_fabric_perception import bench
from obb_fabric_perception.fabric_obb import FabricObbParams
from obb_fabric_sim.fabrics import fabric_by_name


def register(subparsers, bench) -> None:
    """Add this package's verbs to `subparsers` and its benchmarks to `bench`."""
    perceive = subparsers.add_parser(
        'perceive', help='fabric OBB of every camera frame of a bag (paper III-A)')
    perceive.add_argument('bags', nargs='+', metavar='BAG',
                          help='MCAP bag(s) with /camera/points and /robot/endpoint')
    perceive.add_argument('--json', action='store_true', help='one JSON object per frame')
    perceive.add_argument('--truth', action='store_true',
                          help="compare with the twin's /sim/fabric_obb and /sim/obstacles "
                          'and print the accuracy summary over all the bags')
    perceive.add_argument('--obstacles', choices=('detect', 'truth', 'none'), default='detect',
                          help='obstacle boxes cut out of the fabric region: detected in the '
                          "first frames (as the running graph does), the bag's truth, or none")
    perceive.add_argument('--fabric', default='A',
                          help="the fabric's size for the extraction region and the partial "
                          'test: A..D (Table I, optional size -M/-L/-S) or tshirt (default A)')
    perceive.set_defaults(func=_perceive)
    obstacles = subparsers.add_parser(
        'obstacles', help='obstacles detected from their top surface in a bag (paper V-C3)')
    obstacles.add_argument('bag', help='MCAP bag with /camera/points')
    obstacles.add_argument('--json', action='store_true', help='print JSON')
    obstacles.add_argument('--frames', type=int, default=5, help='frames to average (5)')
    obstacles.set_defaults(func=_obstacles)
    perception = bench.add_parser(
        'perception', help="cropped fabric pipeline vs the paper's whole-frame order")
    perception.add_argument('--frames', type=int, default=8,
                            help='distinct full-resolution frames (8)')
    perception.add_argument('--naive-frames', type=int, default=4,
                            help='frames also run through the whole-frame chain (4; ~10 s each)')
    perception.add_argument('--repeats', type=int, default=5,
                            help='passes of the fast pipeline over the frames (5)')
    perception.add_argument('--bag', help='take the frames from this bag instead of synthetic')
    perception.add_argument('--json', action='store_true', help='print JSON')
    perception.set_defaults(func=_bench)


def _obstacle_text(o) -> str:
    return (f'x [{1e3 * o.x_min:.1f}, {1e3 * o.x_max:.1f}] mm  y [{1e3 * o.y_min:.1f}, '
            f'{1e3 * o.y_max:.1f}] mm  z_max {1e3 * o.z_max:.1f} mm  ({o.point_count} points)')


def _perceive(args) -> int:
    from obb_fabric_perception import offline
    spec = fabric_by_name(args.fabric)
    params = FabricObbParams(fabric_width=spec.width, fabric_height=spec.height)
    all_frames, obstacle_rows = [], []
    for bag in args.bags:
        truth = offline.bag_truth_obstacles(bag) if (args.truth or args.obstacles == 'truth') \
            else []
        cut = {'detect': lambda b=bag: offline.bag_obstacles(b), 'truth': lambda t=truth: t,
               'none': list}[args.obstacles]()
        frames = offline.perceive_bag(bag, params, obstacles=cut)
        all_frames += frames
        if args.truth and args.obstacles == 'detect':
            obstacle_rows += [dict(row, bag=bag) if row else {'bag': bag, 'missed': True}
                              for row in offline.obstacle_accuracy(cut, truth)]
        for frame in frames:
            _print_frame(frame, bag if len(args.bags) > 1 else None, args.json)
    if args.truth:
        summary = {'bags': len(args.bags), 'obb': offline.obb_accuracy(all_frames),
                   'obstacles': obstacle_rows}
        print(json.dumps({'accuracy': summary}) if args.json
              else 'accuracy: ' + json.dumps(summary, indent=2))
    return 0


def _print_frame(frame, bag, as_json: bool) -> None:
    if as_json:
        print(json.dumps(dict(frame.as_dict(), **({'bag': bag} if bag else {}))))
        return
    prefix = f'{bag}  ' if bag else ''
    if frame.state is None:
        print(f'{prefix}{frame.stamp:.3f}  no OBB: {frame.reason}')
        return
    c, s, t = 1e3 * frame.state[:3], 1e3 * frame.state[3:6], frame.state[6]
    print(f'{prefix}{frame.stamp:.3f}  center ({c[0]:.1f}, {c[1]:.1f}, {c[2]:.1f}) mm  size '
          f'({s[0]:.1f}, {s[1]:.1f}, {s[2]:.1f}) mm  theta {t:.4f} rad  '
          f'{frame.point_count} points{"  partial" if frame.partial else ""}')


def _obstacles(args) -> int:
    from obb_fabric_perception import offline
    found = offline.bag_obstacles(args.bag, frames=args.frames)
    if args.json:
        print(json.dumps([{'x_min': o.x_min, 'x_max': o.x_max, 'z_max': o.z_max,
                           'min_corner': o.min_corner().tolist(),
                           'max_corner': o.max_corner().tolist(),
                           'point_count': o.point_count} for o in found]))
    else:
        print(f'{len(found)} obstacle(s)')
        for o in found:
            print('  ' + _obstacle_text(o))
    return 0


def _bench(args) -> int:
    frames = (bench.recorded_frames(args.bag, args.frames) if args.bag
              else bench.synthetic_frames(args.frames))
    summary = bench.run_benchmark(frames, args.naive_frames, args.repeats)
    if args.json:
        print(json.dumps(summary))
        return 0
    print(f'perception bench: {summary["frames"]} frames of 1120 x 800 '
          f'({"bag" if args.bag else "synthetic"})')
    print(f'  cropped pipeline  median {summary["fast_median_ms"]:8.1f} ms  p95 '
          f'{summary["fast_p95_ms"]:8.1f} ms  ({summary["fast_runs"]} runs)')
    print(f'  paper order       median {summary["naive_median_ms"]:8.1f} ms  p95 '
          f'{summary["naive_p95_ms"]:8.1f} ms  ({summary["naive_runs"]} runs)')
    print(f'  CPU time median: cropped {summary["fast_cpu_median_ms"]:.1f} ms, paper order '
          f'{summary["naive_cpu_median_ms"]:.1f} ms; load average {summary["load_average"]:.1f} '
          f'on {summary["cpus"]} CPUs')
    print(f'  ratio {summary["ratio"]:.0f}x; largest OBB difference over '
          f'{summary["compared"]} frames: center {summary["max_center_diff_mm"]:.4f} mm, size '
          f'{summary["max_size_diff_mm"]:.4f} mm, theta {summary["max_theta_diff_deg"]:.5f} deg')
    return 0
