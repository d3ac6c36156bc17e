"""Verbs of obb_fabric_sim for the `obb-fabric` CLI: `sim collect` and `bench sim`."""

import argparse
import json

import numpy as np

from obb_fabric.cell_geometry import START
from obb_fabric_sim.cell import SimCell, run_trial
from obb_fabric_sim.cloth import DEFAULT_PHYSICS, PHYSICS
from obb_fabric_sim.scene import parse_obstacle


def _resolution(text: str) -> tuple:
    """'WIDTHxHEIGHT' in pixels."""
    try:
        width, height = (int(v) for v in text.lower().split('x'))
    except ValueError:
        raise argparse.ArgumentTypeError(f'resolution {text!r}: expected WIDTHxHEIGHT') from None
    return width, height


def register(subparsers, bench) -> None:
    """Add this package's verbs to `subparsers` and its benchmarks to `bench`."""
    sim = subparsers.add_parser('sim', help='digital twin of the robot cell')
    verbs = sim.add_subparsers(dest='sim_verb', metavar='VERB', required=True)
    collect = verbs.add_parser(
        'collect', help='record trajectories of the paper protocol as MCAP bags',
        description='p_c uniform in ABCD (or the T-shirt box with --3d), fixed p_s, p_g, '
        'v_c^x = -0.8 m/s; 0.5 s at rest before, 0.5 s after; one bag per trajectory.')
    collect.add_argument('--out', required=True, help='output folder')
    collect.add_argument('--trajectories', type=int, default=10, help='number of trajectories')
    collect.add_argument('--seed', type=int, default=0, help='seed of the whole collection')
    collect.add_argument('--fabric', default='A',
                         help='A, B, C, D (Table I), with an optional size -M/-L/-S, or tshirt')
    collect.add_argument('--obstacle', default='none',
                         help='none, case1..case4, fig10 or XMIN,XMAX,ZMAX [m]; with --3d any '
                         "value but none places the T-shirt scenario's sewing machine")
    collect.add_argument('--3d', dest='three_d', action='store_true',
                         help='the T-shirt scenario (paper V-C4): 3D p_s, p_g and p_c box')
    collect.add_argument('--resolution', type=_resolution, default=(280, 200),
                         help='camera resolution WIDTHxHEIGHT (full: 1120x800) [px]')
    collect.add_argument('--variation', type=float, default=1.0,
                         help='scale of airflow and fabric variation (1 calibrated, 0 none)')
    collect.add_argument('--workers', type=int, default=2, help='processes')
    collect.add_argument('--prefix', default='trial', help='bag names: PREFIX_NNNN.mcap')
    _physics_argument(collect, three_d=True)
    collect.set_defaults(func=_collect)
    trial = verbs.add_parser('trial', help='execute one transport N times; print d_min')
    trial.add_argument('--control', required=True,
                       help='p_c as X,Z [m] (y = p_s^y) or X,Y,Z')
    trial.add_argument('--obstacle', default='case1', help='as for collect')
    trial.add_argument('--fabric', default='A', help='as for collect')
    trial.add_argument('--repeats', type=int, default=20, help='trials, seeds SEED.. SEED+N-1')
    trial.add_argument('--seed', type=int, default=1000, help='first seed')
    trial.add_argument('--variation', type=float, default=1.0, help='as for collect')
    trial.add_argument('--json', action='store_true', help='print JSON')
    _physics_argument(trial)
    trial.set_defaults(func=_trial)
    figures = verbs.add_parser('figures', help='the plots and numbers of docs/digital-twin.md')
    figures.add_argument('--out', default='docs/img', help='folder for twin_*.png')
    figures.add_argument('--repeats', type=int, default=20, help='trials per trajectory')
    figures.add_argument('--suffix', default='', help='appended to the file names')
    _physics_argument(figures)
    figures.set_defaults(func=_figures)
    speed = bench.add_parser(
        'sim', help='the twin against textbook physics, and its speed (simulated s per wall s)',
        description='Prints the textbook checks of obb_fabric_sim.validation for one cloth '
        'model (twin, textbook, ratio, tolerance), then the speed of a case 1 trial with '
        "each model, with the ratio to 'v1' measured in the same run.")
    speed.add_argument('--resolution', type=_resolution, default=(280, 200))
    _physics_argument(speed)
    speed.add_argument('--quick', action='store_true',
                       help='fabrics A and B only, no convergence runs')
    speed.add_argument('--no-textbook', action='store_true', help='speed only')
    speed.add_argument('--no-speed', action='store_true', help='textbook checks only')
    speed.add_argument('--batch', type=int, default=16, metavar='K',
                       help='also time K seeds of case 1 as one batch (run_trials) against '
                       'one by one, on the --physics model (0: not)')
    speed.add_argument('--singles', type=int, default=3,
                       help='how many of the batch seeds are timed one by one')
    speed.set_defaults(func=_bench)


def _physics_argument(parser, three_d=False) -> None:
    from obb_fabric_sim.collect import THREE_D_PHYSICS

    default = f'default {DEFAULT_PHYSICS!r}' + (
        f", with --3d {THREE_D_PHYSICS!r} (the T-shirt model's twin)" if three_d else '')
    parser.add_argument('--physics', choices=sorted(PHYSICS), default=None if three_d else
                        DEFAULT_PHYSICS,
                        help="cloth model: 'v2' (added mass of the air, converged "
                        "discretisation; the shipped 2D models' twin) or 'v1' (the earlier "
                        f'twin); {default}; docs/digital-twin.md')


def _collect(args) -> int:
    from obb_fabric_sim.collect import collect

    parse_obstacle(None if args.three_d else args.obstacle)  # fail before starting workers
    summaries = collect(args.out, args.trajectories, args.seed, args.fabric, args.obstacle,
                        args.three_d, *args.resolution, args.variation, args.workers,
                        prefix=args.prefix, physics=args.physics)
    contacts = sum(s['contact'] for s in summaries)
    print(f'{len(summaries)} bags in {args.out}; {contacts} with fabric-obstacle contact')
    return 0


def _trial(args) -> int:


    from obb_fabric_sim.collect import make_trajectory

    values = [float(v) for v in args.control.split(',')]
    control = (values[0], float(START[1]), values[1]) if len(values) == 2 else tuple(values)
    trajectory = make_trajectory(control)
    cell = SimCell(args.fabric, args.obstacle, args.seed, args.variation, camera=None,
                   endpoint=trajectory.start, physics=args.physics)
    results = [run_trial(trajectory, seed=args.seed + k, cell=cell, render=False)
               for k in range(args.repeats)]
    d = np.array([r.min_distance for r in results])
    obb = np.array([r.obb_min_distance for r in results])
    summary = {'control': control, 'obstacle': args.obstacle, 'fabric': args.fabric,
               'physics': args.physics,
               'd_min': d.tolist(), 'obb_d_min': obb.tolist(),
               'contacts': int(sum(r.contact for r in results))}
    if args.json:
        print(json.dumps(summary))
    else:
        print(f'{args.repeats} trials of p_c = {control} past {args.obstacle}: true d_min '
              f'{d.mean() * 1e3:.1f} +- {d.std() * 1e3:.1f} mm (min {d.min() * 1e3:.1f}), OBB '
              f'd_min {obb.mean() * 1e3:.1f} +- {obb.std() * 1e3:.1f} mm, '
              f'{summary["contacts"]} with contact')
    return 0


def _figures(args) -> int:
    from obb_fabric_sim.figures import make_figures

    print(json.dumps(make_figures(args.out, args.repeats, args.physics, args.suffix), indent=2))
    return 0


def _bench(args) -> int:
    from obb_fabric_sim.speed import measure_batch, measure_speed
    from obb_fabric_sim.validation import table

    if not args.no_textbook:
        print(f'textbook checks, cloth model {args.physics!r}:')
        kwargs = {'fabrics': ('A', 'B'), 'convergence_fabrics': ()} if args.quick else {}
        for line in table(args.physics, **kwargs):
            print(line, flush=True)
    if not args.no_speed:
        for line in measure_speed(*args.resolution):
            print(line, flush=True)
    if args.batch > 0:
        for line in measure_batch(args.batch, max(1, args.singles), args.physics):
            print(line, flush=True)
    return 0
