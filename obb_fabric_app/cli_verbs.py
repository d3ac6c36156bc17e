"""Verbs of the shared package for the `obb-fabric` CLI: bring-up and bag inspection."""

import collections
import dataclasses
import json
import shlex
import subprocess
import sys

from obb_fabric.errors import CliError
from obb_fabric.paths import bags_dir, config_dir
from obb_fabric_app import graph_bench, monitor_bench
from obb_fabric_app.bringup import MODES, SIM_OVERRIDES, graph_args, run_in_process, run_processes
from obb_fabric_app.calibration import collect, fit_decision, fit_pairs, load_pairs
from obb_fabric_app.main_job import run_demo
from obb_fabric_app.node_params import check_overrides
from obb_fabric_app.trials import Scenario, _resolve, run_scenario
from obb_fabric_planner.risk import calibration_path, checkpoint_digest, save_calibration
from obb_fabric_predictor.config import PRECISIONS


def register(subparsers, bench) -> None:
    """Add this package's verbs to `subparsers` and its benchmarks to `bench`."""
    demo = subparsers.add_parser(
        'demo', help='the main job: plan and execute a transport in the digital twin, end to end')
    demo.add_argument('--obstacle', action='append', metavar='CASE|XMIN,XMAX,ZMAX',
                      help='twin obstacle: case1..case4, fig10 or XMIN,XMAX,ZMAX [m]; '
                      'repeatable (default: case1)')
    demo.add_argument('--bag', help='replay this bag through the nodes instead (plan only)')
    demo.add_argument('--model', default='',
                      help="planner predictor: checkpoint, 'rigid' or 'physics' (default: shipped)")
    demo.add_argument('--seed', type=int, default=0, help="seed of the twin's random factors")
    demo.add_argument('--gust', metavar='SPEED[,TIME]',
                      help='a gust the plan does not know: air along -x rising to SPEED [m/s] '
                           'from TIME [s, default 0.2] after the motion starts (the motion '
                           'monitor reacts to it)')
    demo.add_argument('--fabric', default='', help="the twin's fabric (A..D; default A, the "
                                                   "model's): B, heavier than planned")
    demo.add_argument('--plot', default='out/demo.png', help='where to write the plot (PNG)')
    demo.add_argument('--json', metavar='FILE', help='also write the report as JSON')
    demo.add_argument('--timeout', type=float, default=300.0, help='give up after S seconds')
    demo.set_defaults(func=_demo)

    bringup = subparsers.add_parser(
        'bringup', help='start the node graph (digital twin, bag replay or live cell)')
    mode = bringup.add_mutually_exclusive_group(required=True)
    mode.add_argument('--sim', action='store_true', help='the digital twin cell (with fake RC8)')
    mode.add_argument('--bag', metavar='BAG', help='replay a recorded MCAP bag instead')
    mode.add_argument('--live', action='store_true', help='a real camera driver and RC8')
    mode.add_argument('--standard', action='store_true',
                      help='a real camera driver and a robot with standard interfaces '
                           '(PoseStamped/TwistStamped or TF; endpoint_adapter)')
    where = bringup.add_mutually_exclusive_group()
    where.add_argument('--processes', action='store_true',
                       help='one OS process per node, as ros2 launch runs them (the default)')
    where.add_argument('--in-process', action='store_true',
                       help='all nodes in this process, an executor and a thread each (tests, '
                            'debugging; they share one interpreter lock)')
    bringup.add_argument('--duration', type=float, metavar='S',
                         help='stop after S seconds (default: until Ctrl-C)')
    bringup.add_argument('-p', '--param', action='append', default=[], metavar='NODE:NAME:=VALUE',
                         help='override a parameter of one node, e.g. bag_player:rate:=2.0')
    bringup.add_argument('--namespace', default='', metavar='NS',
                         help='run every node in namespace NS (topics /NS/camera/points, ...)')
    bringup.add_argument('--use-sim-time', choices=('auto', 'true', 'false'), default='auto',
                         help='run on /clock (auto: bag mode, and sim mode with '
                              'sim_cell:publish_clock:=true)')
    bringup.add_argument('-r', '--remap', action='append', default=[], metavar='FROM:=TO',
                         help='remap a name in every node, e.g. camera/points:=/cam/depth/points')
    bringup.set_defaults(func=_bringup)

    trials = subparsers.add_parser(
        'trials', help='closed-loop trials in the twin: plan, execute N times, count collisions')
    trials.add_argument('--scenario', default=None, metavar='FILE',
                        help='scenario YAML (default: config/scenarios/paper_table3.yaml)')
    trials.add_argument('--trials', type=int, help='executions per plan (overrides the file)')
    trials.add_argument('--predictor', help="'rigid', 'physics' or a checkpoint (overrides)")
    trials.add_argument('--precision', choices=PRECISIONS,
                        help="a learned predictor's matrix products (overrides; default float32)")
    trials.add_argument('--physics', help="the twin's cloth model, e.g. v1 (overrides; default: "
                                          "the twin's default)")
    trials.add_argument('--cases', metavar='FIRST:END',
                        help="only the scenario's cases FIRST..END-1 (0-based), e.g. a long "
                             'verification in parts')
    trials.add_argument('--workers', type=int, default=2,
                        help='twin execution processes (default 2)')
    trials.add_argument('--json', metavar='FILE', help='write all results as JSON')
    trials.add_argument('--plot', metavar='FILE', help='write a Fig. 10-like plot (PNG)')
    trials.set_defaults(func=_trials)

    calibrate = subparsers.add_parser(
        'calibrate', help="the risk margin: collect twin pairs over the planner's candidates, "
                          'fit the split-conformal margin (models/X.calibration.json)')
    steps = calibrate.add_subparsers(dest='step', metavar='STEP', required=True)
    collect = steps.add_parser('collect', help='random scenes A-D planned at every margin: '
                                               'their plans and other candidates executed in '
                                               'the twin (resumable)')
    collect.add_argument('--out', default='out/calibration/pairs.jsonl', metavar='FILE',
                         help='JSON lines, appended; scenes already there are skipped')
    collect.add_argument('--scenes', default='0:200', metavar='FIRST:END',
                         help='scene seeds FIRST..END-1 (default 0:200)')
    collect.add_argument('--per-scene', type=int, default=8,
                         help='candidates executed per scene (default 8)')
    collect.add_argument('--workers', type=int, default=2, help='processes (default 2)')
    collect.add_argument('--model', default='models/obb_transformer.pt', metavar='CKPT')
    collect.add_argument('--precision', choices=PRECISIONS, default='float32')
    collect.add_argument('--fabrics', default='A,B,C,D',
                         help='fabrics the scenes draw from (default A,B,C,D)')
    collect.add_argument('--physics', default=None,
                         help="the twin's cloth model (default: the twin's default)")
    collect.set_defaults(func=_calibrate_collect)
    fit = steps.add_parser('fit', help='write the calibration file beside the model')
    fit.add_argument('pairs', nargs='+', metavar='FILE', help='collected JSON lines')
    fit.add_argument('--alpha', type=float, default=0.001,
                     help='risk of a contact per transport (default 0.001)')
    fit.add_argument('--model', default='models/obb_transformer.pt', metavar='CKPT')
    fit.add_argument('--out', metavar='FILE', help='default: beside the model')
    fit.add_argument('--note', default='', help="the data's provenance for the card (commit, "
                                                "twin physics, collect commands)")
    fit.add_argument('--fabric', help='condition on one fabric: fit its pairs only (the '
                                      'card still lists every fabric)')
    fit.add_argument('--rule', choices=('decision', 'pairs'), default='decision',
                     help='decision (default): Learn then Test on the plans each scene '
                     'chooses per margin; pairs: split conformal over every executed candidate')
    fit.add_argument('--delta', type=float, default=0.05,
                     help='decision rule: 1 - the confidence (default 0.05)')
    fit.add_argument('--loss', choices=('contact', 'score'), default='contact',
                     help="decision rule: a scene's loss, the contact of the candidate sent "
                     '(default) or its score above the margin (stricter)')
    fit.set_defaults(func=_calibrate_fit)

    graph = bench.add_parser('graph', help='rates and capture-to-box latency of `bringup --bag` '
                                           'over DDS, against the bag and the pipeline alone')
    graph.add_argument('--bag', default=None, metavar='BAG',
                       help='bag to replay, looped (default: the shipped twin_A_case1_s2)')
    graph.add_argument('--duration', type=float, default=20.0, metavar='S',
                       help='seconds measured (default 20)')
    graph_where = graph.add_mutually_exclusive_group()
    graph_where.add_argument('--processes', action='store_true',
                             help='only one process per node (default: both ways, one after '
                                  'the other)')
    graph_where.add_argument('--in-process', action='store_true',
                             help='only all nodes in one process')
    graph.add_argument('-p', '--param', action='append', default=[], metavar='NODE:NAME:=VALUE',
                       help='a parameter override for the graph, as bringup takes it')
    graph.add_argument('--baseline-tree', metavar='DIR',
                       help='also measure the graph of another checkout (e.g. `git archive` of '
                            'an older commit) in the same run')
    graph.set_defaults(func=_bench_graph)
    monitor = bench.add_parser('monitor', help="the motion monitor's latency, camera frame to "
                               'a tail at the bridge, against a full replan (issue 15)')
    monitor.add_argument('--model', default='', help='predictor (default: the shipped model)')
    monitor.add_argument('--threads', type=int, default=1, help='torch CPU threads')
    monitor.add_argument('--seed', type=int, default=7, help="seed of the twin's factors")
    monitor.add_argument('--precision', choices=PRECISIONS, default='bfloat16',
                         help="the model's matrix products (the node's default, bfloat16)")
    monitor.set_defaults(func=_bench_monitor)

    info = subparsers.add_parser('bag-info', help='list the topics, types, QoS and counts of a bag')
    info.add_argument('bag', metavar='BAG')
    info.set_defaults(func=_bag_info)


def _demo(args) -> int:
    gust = None
    if args.gust:
        try:
            values = [float(v) for v in args.gust.split(',')]
        except ValueError:
            raise CliError(f'--gust: expected SPEED[,TIME], got {args.gust!r}') from None
        if len(values) > 2 or values[0] <= 0:
            raise CliError(f'--gust: expected SPEED > 0 [m/s] and TIME [s], got {args.gust!r}')
        gust = (values[0], values[1] if len(values) > 1 else 0.2)
    report = run_demo(args.obstacle or ['case1'], args.bag, args.model, args.plot, args.seed,
                      args.timeout, gust=gust, fabric=args.fabric)
    if args.json:
        with open(args.json, 'w') as f:
            json.dump(dataclasses.asdict(report), f, indent=1)
    return 0 if report.success and not report.contact else 1


def _bringup(args) -> int:
    mode = 'sim' if args.sim else 'live' if args.live else 'standard' if args.standard \
        else 'bag'
    overrides = (SIM_OVERRIDES if mode == 'sim' else []) + list(args.param)
    if args.bag:
        overrides.insert(0, f'bag_player:bag_path:={args.bag}')
    try:
        check_overrides(overrides, MODES[mode])     # before any node starts
    except ValueError as error:
        raise CliError(f'-p {error}') from None
    sim_time = {'auto': None, 'true': True, 'false': False}[args.use_sim_time]
    shared = graph_args(mode, args.namespace, sim_time, args.remap, overrides)
    runner = run_in_process if args.in_process else run_processes
    where = f' in /{args.namespace.strip("/")}' if args.namespace else ''
    print(f'bring-up {mode}{where}: {", ".join(MODES[mode])}')
    return runner(MODES[mode], overrides, args.duration, shared)


def _bench_monitor(args) -> int:
    return monitor_bench.run(args.model, args.threads, args.seed, args.precision)


def _bench_graph(args) -> int:
    bag = args.bag or str(bags_dir() / 'twin_A_case1_s2_0000.mcap')
    ways = [True] if args.processes else [False] if args.in_process else [True, False]
    return graph_bench.run(bag, args.duration, ways, args.param, args.baseline_tree)


def _trials(args) -> int:
    scenario = Scenario.load(args.scenario or config_dir() / 'scenarios' / 'paper_table3.yaml')
    changes = {k: v for k, v in (('trials', args.trials), ('predictor', args.predictor),
                                 ('precision', args.precision), ('physics', args.physics)) if v}
    if args.cases:
        try:
            first, end = (int(v) for v in args.cases.split(':'))
        except ValueError:
            raise CliError(f'--cases: expected FIRST:END, got {args.cases!r}') from None
        if not 0 <= first < end <= len(scenario.cases):
            raise CliError(f'--cases {args.cases}: the scenario has {len(scenario.cases)} cases')
        changes['cases'] = scenario.cases[first:end]
    scenario = dataclasses.replace(scenario, **changes)
    report = run_scenario(scenario, workers=args.workers)
    print(f"twin physics {report['physics']}; {report['twin_executions']} twin executions run "
          '(an execution two margins share runs once)')
    print(f"{'case':8s} {'d*':>6s} {'kind':>9s} {'p_c x,z [mm]':>14s} {'path':>7s} "
          f"{'naive':>7s} {'pred':>7s} {'n.pred':>7s} {'obs mean':>8s} {'std':>5s} {'min':>6s} "
          f"{'coll':>6s}")
    for r in report['results']:
        pc = f"{r['control'][0] * 1000:.0f},{r['control'][2] * 1000:.0f}" if r['control'] \
            else '-'
        print(f"{r['case']:8s} {r['margin'] * 1000:6.1f} {r['kind']:>9s} {pc:>14s} "
              f"{r['path_length'] * 1000:7.1f} {r['naive_path_length'] * 1000:7.1f} "
              f"{r['predicted_d_min'] * 1000:7.1f} {r['naive_predicted_d_min'] * 1000:7.1f} "
              f"{r['observed_mean'] * 1000:8.1f} "
              f"{r['observed_std'] * 1000:5.1f} {r['observed_min'] * 1000:6.1f} "
              f"{r['collisions']:3d}/{r['trials']:<3d}")
    for row in report['summary']:
        print(f"d*_min {row['margin'] * 1000:.1f} mm ({row['source']}): {row['collisions']} "
              f"collisions in {row['executions']} executions over {row['scenes']} scenes, rate "
              f"{row['rate'] * 100:.2f}%, Clopper-Pearson 95% upper bound "
              f"{row['upper_95'] * 100:.2f}%; mean path {row['mean_path_length'] * 1000:.1f} mm "
              f"({row['naive']} naive)")
    for row in report.get('monitor', []):
        print(f"{'with' if row['monitor'] else 'without'} the monitor: {row['collisions']} "
              f"collisions in {row['executions']} executions; {row['interventions']} with an "
              f"intervention ({row['replans']} replans, {row['stops']} stops, "
              f"{row['false_stops']} false); {row['changed_paths']} paths changed, mean "
              f"{row['mean_path_length'] * 1000:.1f} mm; {row['reached_goal']} reached the "
              f"goal, mean time {row['mean_time_to_goal']:.3f} s; min observed d_min "
              f"{row['min_observed_d_min'] * 1000:.1f} mm; median decision "
              f"{row['median_decision_s'] * 1000:.0f} ms")
    if args.json:
        with open(args.json, 'w') as f:
            json.dump(report, f, indent=1)
    if args.plot:
        from obb_fabric_app.trials_plot import plot_trials
        plot_trials(report, args.plot)
    return 0


def _calibrate_collect(args) -> int:
    try:
        first, end = (int(v) for v in args.scenes.split(':'))
    except ValueError:
        raise CliError(f'--scenes: expected FIRST:END, got {args.scenes!r}') from None
    added = collect(args.out, range(first, end), _resolve(args.model), args.per_scene,
                    args.workers, args.precision, fabrics=tuple(args.fabrics.split(',')),
                    physics=args.physics)
    print(f'{added} pairs added to {args.out}')
    return 0


def _calibrate_fit(args) -> int:
    model = _resolve(args.model)
    commit = subprocess.run(['git', 'rev-parse', '--short', 'HEAD'], capture_output=True,
                            text=True).stdout.strip()
    card = {'model': args.model, 'data': args.pairs, 'commit': commit, 'note': args.note,
            'command': 'obb-fabric ' + ' '.join(shlex.quote(a) for a in sys.argv[1:])}
    if args.rule == 'decision':
        data = fit_decision(args.pairs, args.alpha, card, args.delta, checkpoint_digest(model),
                            args.loss)
        path = save_calibration(args.out or calibration_path(model), data)
        print(f"margin {data['margin'] * 1000:.1f} mm at alpha {args.alpha:g}, delta "
              f"{args.delta:g}: Learn then Test over {data['n']} scenes, loss {args.loss}")
        for row in data['table']:
            print(f"  {row['margin'] * 1000:6.1f} mm  losses {row['losses']:3d} of {row['n']}"
                  f"  p {row['p_value']:.3g}  {'certified' if row['certified'] else '-'}")
        print(f'wrote {path}')
        return 0
    data = fit_pairs(load_pairs(args.pairs), args.alpha, card, args.fabric,
                     checkpoint_digest(model))
    path = save_calibration(args.out or calibration_path(model), data)
    print(f"margin {data['margin'] * 1000:.1f} mm at alpha {args.alpha:g}: rank {data['rank']} "
          f"of {data['n']} pairs ({data['card']['scenes']} scenes, "
          f"{data['card']['contacts']} contacts); 95% bound on the exceedance "
          f"{data['card']['confidence']['exceedance_upper_95'] * 100:.2f}%")
    for name, g in data['card']['groups'].items():
        print(f"  {name:24s} n {g['n']:4d}  above {g['above_margin']:3d}  mean "
              f"{g['mean_mm']:6.1f} mm  max {g['max_mm']:6.1f} mm")
    print(f'wrote {path}')
    return 0


def _bag_info(args) -> int:
    from obb_fabric.bag import BagReader
    reader = BagReader(args.bag)
    counts, first, last = collections.Counter(), {}, {}
    for topic, _, _, log_time in reader.raw_messages():
        counts[topic] += 1
        first.setdefault(topic, log_time)
        last[topic] = log_time
    for topic, info in sorted(reader.channels().items()):
        n = counts[topic]
        span = (last.get(topic, 0) - first.get(topic, 0)) / 1e9
        rate = (n - 1) / span if n > 1 and span > 0 else 0.0
        print(f'{topic:28s} {info["type"]:40s} {info["qos"]:8s} {n:6d} msgs {rate:7.1f} Hz')
    return 1 if reader.damage else 0
