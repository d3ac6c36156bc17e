"""Verbs of obb_fabric_planner for the `obb-fabric` CLI: `plan` and `bench planner`.

Arguments are in SI units (m); reports print mm like the paper.
"""

import argparse
import json
import os
import sys

from obb_fabric.cell_geometry import CLEARANCE_THRESHOLD, GOAL, PAPER_CASES, START, TSHIRT_SCENARIO
from obb_fabric.clearance import BoxObstacle
from obb_fabric.errors import CliError
from obb_fabric.parameters import add_arguments, overrides
from obb_fabric_planner.bench import (
    SEARCH_VARIANTS,
    bench_planner,
    bench_search,
    print_grid_header,
    print_header,
    print_row,
    print_search_header,
    print_search_row,
    print_search_verdict,
    print_verdict,
)
from obb_fabric_planner.candidates import box_candidates, grid_candidates
from obb_fabric_planner.planner import PlannerSettings
from obb_fabric_planner.plot import plot_plan
from obb_fabric_planner.risk import resolve_margin
from obb_fabric_planner.scene_check import SceneError, check_obstacles
from obb_fabric_planner.search import plan as plan_scene
from obb_fabric_planner.transport_planner_params import TransportPlannerParams
from obb_fabric_predictor.baselines import at_rest_observation
from obb_fabric_predictor.config import PRECISIONS
from obb_fabric_predictor.registry import load_model

#: The transport_planner parameters `plan` takes as options (--search, --dx, --no-prune, ...).
PLAN_POLICY = ('search', 'on_no_safe_candidate', 'search_dx', 'search_dz', 'prune',
               'early_stop')
#: Where `plan` differs from the node: its table and figure show every candidate's d_min.
PLAN_DEFAULTS = {'early_stop': False}


def register(subparsers, bench) -> None:
    """Add this package's verbs to `subparsers` and its benchmarks to `bench`."""
    plan = subparsers.add_parser(
        'plan', help='plan the shortest collision-free transport past obstacles (paper IV-B)',
        description='Predict the fabric along every control-point candidate, keep those whose '
        'predicted d_min exceeds the clearance, pick the shortest. Exit code 1 when no '
        'candidate is safe.')
    plan.add_argument('--obstacle', action='append', type=_obstacle, default=[],
                      metavar='XMIN,XMAX,ZMAX',
                      help='an obstacle x_min <= x <= x_max, z <= z_max [m, base_link]; repeatable')
    plan.add_argument('--box', action='append', type=_box, default=[],
                      metavar='XMIN,YMIN,ZMIN,XMAX,YMAX,ZMAX',
                      help='a 3D box obstacle by its corners [m, base_link]; repeatable (with '
                      '--3d: instead of the sewing machine)')
    plan.add_argument('--case', choices=[case.name for case in PAPER_CASES],
                      help="one of the paper's obstacle cases (Table III, fig10)")
    plan.add_argument('--3d', dest='three_d', action='store_true',
                      help='the T-shirt scenario (V-C4): 3D candidates, the sewing-machine box')
    plan.add_argument('--model', default='', metavar='CKPT|rigid',
                      help='predictor: a checkpoint, rigid or physics (default: the shipped '
                      'models/obb_transformer.pt, else rigid)')
    plan.add_argument('--precision', default='float32', choices=PRECISIONS,
                      help='layers of a learned model in float32 or bfloat16 (faster with AMX)')
    plan.add_argument('--clearance', default='calibrated', metavar='M|calibrated',
                      help="safety margin d*_min [m], or 'calibrated' (default): the model's "
                      'calibration file (models/X.calibration.json), else, with a warning, '
                      f'{CLEARANCE_THRESHOLD}')
    # The search policy is the planner node's: its parameters' flags, help and checks.
    add_arguments(plan.add_argument_group('planning policy (transport_planner parameters)'),
                  TransportPlannerParams, only=PLAN_POLICY, defaults=PLAN_DEFAULTS)
    plan.add_argument('--json', action='store_true', help='print the result as JSON')
    plan.add_argument('--plot', metavar='FILE', help='write a figure like Figs 6 and 11')
    plan.set_defaults(func=_plan)

    planner = bench.add_parser(
        'planner', help='latency of a whole plan: paper grid vs scene search; 25 and 1681 '
        'candidates, batched vs loop')
    planner.add_argument('--model', default='', metavar='CKPT|rigid',
                         help='predictor (default: the shipped models/obb_transformer.pt, else '
                         'rigid)')
    planner.add_argument('--precision', default='float32', choices=PRECISIONS,
                         help='layers of a learned model in float32 or bfloat16')
    planner.add_argument('--repeats', type=int, default=5, help='timed runs per case')
    planner.add_argument('--threads', type=int, default=2,
                         help='torch CPU threads of a learned model (default 2)')
    planner.add_argument('--search-only', action='store_true',
                         help='only the paper grid against the scene search (part 1)')
    planner.add_argument('--variants', default='', metavar='LABEL,...',
                         help='part 1 only these ways of planning (default: all of '
                         f'{", ".join(label for label, *_ in SEARCH_VARIANTS)})')
    planner.add_argument('--clearance', default='calibrated', metavar='M|calibrated',
                         help="part 1's safety margin d*_min [m], or 'calibrated' (default): "
                         "the model's calibration file, else, with a warning, "
                         f'{CLEARANCE_THRESHOLD}')
    planner.set_defaults(func=_bench)


def _obstacle(text: str):
    """Parse 'XMIN,XMAX,ZMAX' [m] into a 2D BoxObstacle."""
    try:
        x_min, x_max, z_max = (float(v) for v in text.split(','))
        return BoxObstacle(x_min, x_max, z_max)
    except ValueError as error:
        raise argparse.ArgumentTypeError(f'expected XMIN,XMAX,ZMAX in m: {error}') from None


def _margin(model, clearance: str) -> tuple:
    """Return (d*_min [m], its source) of --clearance M|calibrated for `model`.

    A warning goes to stderr when the model's calibration does not apply.
    """
    try:
        return resolve_margin(model, clearance, CLEARANCE_THRESHOLD,
                              lambda message: print(f'warning: {message}', file=sys.stderr))
    except ValueError:
        raise CliError(f"--clearance: a margin [m] or 'calibrated', got {clearance!r}") \
            from None


def _box(text: str):
    """Parse 'XMIN,YMIN,ZMIN,XMAX,YMAX,ZMAX' [m] into a 3D BoxObstacle."""
    try:
        values = [float(v) for v in text.split(',')]
        if len(values) != 6:
            raise ValueError(f'{len(values)} numbers')
        return BoxObstacle.from_corners(values[:3], values[3:])
    except ValueError as error:
        raise argparse.ArgumentTypeError(
            f'expected XMIN,YMIN,ZMIN,XMAX,YMAX,ZMAX in m: {error}') from None


def _plan(args) -> int:


    policy = TransportPlannerParams(**{**PLAN_DEFAULTS,
                                       **overrides(TransportPlannerParams, args, PLAN_POLICY)})
    obstacles = list(args.obstacle) + list(args.box)
    if args.case:
        case = next(c for c in PAPER_CASES if c.name == args.case)
        obstacles.append(BoxObstacle(case.x_min, case.x_max, case.z_max, case.z_floor))
    predictor, model = load_model(args.model, precision=args.precision)
    window = max(predictor.window, 1)
    margin, margin_source = _margin(model, args.clearance)
    if args.three_d:
        scenario = TSHIRT_SCENARIO
        start, goal = scenario.start, scenario.goal
        controls = box_candidates(start, goal, scenario.search, scenario.steps)
        obstacles = obstacles or [BoxObstacle.from_corners(b.min_corner, b.max_corner)
                                  for b in scenario.obstacles]
        rest = scenario.rest_box()
        observed = at_rest_observation(start, window, rest - [*start, 0, 0, 0, 0])
    else:
        if not obstacles:
            print('give at least one --obstacle XMIN,XMAX,ZMAX or --case NAME')
            return 2
        start, goal = START, GOAL
        controls = grid_candidates(dx=policy.search_dx, dz=policy.search_dz)
        observed = at_rest_observation(start, window)
    try:
        obstacles = check_obstacles(obstacles, start, goal, observed[0][-1])
    except SceneError as error:
        raise CliError(str(error)) from None
    settings = PlannerSettings(clearance_threshold=margin, planar=not args.three_d,
                               prune=policy.prune, early_stop=policy.early_stop,
                               search='paper' if args.three_d else policy.search,
                               on_no_safe_candidate=policy.on_no_safe_candidate)
    result = plan_scene(predictor, start, goal, obstacles, observed, settings, controls)
    summary = {**_summary(result, model), 'clearance_source': margin_source}
    if args.json:
        print(json.dumps(summary, indent=2))
    else:
        _print_summary(summary)
    if args.plot:
        plot_plan(result, obstacles, args.plot)
        if not args.json:
            print(f'figure: {args.plot}')
    return 0 if result.success else 1


def _summary(result, model: str) -> dict:
    """Return the plan as a JSON-ready dict (SI units)."""
    search = result.search
    return {
        'success': result.success,
        'kind': result.kind,
        'message': result.message,
        'model': model,
        'search': result.mode,
        'clearance_threshold': search.settings.clearance_threshold,
        'chosen': {'index': search.chosen if result.kind != 'naive' else None,
                   'control': result.trajectory.control.tolist(),
                   'path_length': result.path_length, 'max_height': result.max_height,
                   'd_min': result.d_min},
        'naive': {'height': result.naive.height, 'path_length': result.naive.path_length,
                  'd_min': result.naive_d_min, 'd_min_complete': result.naive_complete},
        'candidates_total': len(search.candidates),
        'candidates_safe': int(search.safe.sum()),
        'candidates': search.table(),
    }


def _mm(values) -> str:
    return ', '.join(f'{v * 1000:7.1f}' for v in values)


def _print_summary(summary: dict) -> None:
    chosen, naive = summary['chosen'], summary['naive']
    print(f'model: {summary["model"]}; d*_min = {summary["clearance_threshold"] * 1000:.1f} mm '
          f'({summary.get("clearance_source", "explicit")})')
    print(summary['message'])
    label = {'candidate': 'chosen', 'naive': 'chosen: the naive path',
             'none': 'closest (unsafe)'}[summary['kind']]
    where = '' if summary['kind'] == 'naive' else f'p_c = ({_mm(chosen["control"])}) mm, '
    print(f'{label}: {where}path {chosen["path_length"] * 1000:.1f} mm, max height '
          f'{chosen["max_height"] * 1000:.1f} mm, predicted d_min {chosen["d_min"] * 1000:.1f} mm')
    # <= : its prediction stopped once a shorter candidate was safe (planner.Rider)
    print(f'naive: lift to z = {naive["height"] * 1000:.1f} mm, path '
          f'{naive["path_length"] * 1000:.1f} mm, predicted d_min '
          f'{"" if naive["d_min_complete"] else "<="}{naive["d_min"] * 1000:.1f} mm')
    print(f'search: {summary["search"]}, {summary["candidates_total"]} candidates predicted')
    print(f'{"#":>4s}  {"p_c x, y, z [mm]":^27s} {"path mm":>8s} {"d_min mm":>9s}  safe')
    for row in summary['candidates']:
        mark = '*' if row['index'] == chosen['index'] else ' '
        # <= marks the d_min of a candidate whose prediction stopped once it was unsafe.
        d_min = '-' if row['d_min'] is None else \
            f'{"" if row["d_min_complete"] else "<="}{row["d_min"] * 1000:.1f}'
        print(f'{row["index"]:4d}{mark} ({_mm(row["control"])}) {row["path_length"] * 1000:8.1f} '
              f'{d_min:>9s}  {"yes" if row["safe"] else "no"}')


def _bench(args) -> int:
    predictor, model = load_model(args.model, precision=args.precision)
    if 'torch' in sys.modules:
        sys.modules['torch'].set_num_threads(args.threads)
    margin, source = _margin(model, args.clearance)
    variants = [v for v in args.variants.split(',') if v] or None
    print_header(model, args.precision)
    print(f'd*_min {margin * 1e3:.1f} mm ({source})')
    print_search_header()
    try:
        rows = bench_search(predictor, args.repeats, report=print_search_row,
                            clearance_threshold=margin, variants=variants)
    except ValueError as error:
        raise CliError(f'--variants: {error}') from None
    print_search_verdict(rows)
    print(f'load average {os.getloadavg()[0]:.1f}')
    if not args.search_only:
        print_grid_header()
        print_verdict(bench_planner(predictor, args.repeats, report=print_row))
    return 0
