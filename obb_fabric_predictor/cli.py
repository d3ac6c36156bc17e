"""Verbs of obb_fabric_predictor for the `obb-fabric` CLI.

dataset, train, evaluate, bench predictor; msd fit, point-lstm train, candidates build /
evaluate (the paper's other models and the candidate-set figure).
"""

import json
import pathlib
import sys

from obb_fabric.errors import CliError
from obb_fabric.parameters import add_arguments, overrides
from obb_fabric_app import candidate_set
from obb_fabric_predictor.bench import bench_rollout
from obb_fabric_predictor.config import PRECISIONS, ModelConfig, PointLSTMConfig, TrainConfig
from obb_fabric_predictor.dataset import PARTIAL_FRAMES, FabricDataset, build_dataset
from obb_fabric_predictor.figures import plot_rollouts
from obb_fabric_predictor.msd import SEARCH_RANGES, fit_msd, load_msd, save_params
from obb_fabric_predictor.registry import load_predictor, shipped_checkpoint
from obb_fabric_sim.fabrics import fabric_by_name


def _load_dataset(path):
    """Return the FabricDataset at `path`, or raise CliError saying why it is not one."""
    path = pathlib.Path(path)
    if not path.is_file():
        raise CliError(f'--data {path}: no such file')
    try:
        return FabricDataset.load(path)
    except Exception as error:  # noqa: BLE001 (numpy raises many types for a foreign file)
        first = str(error).split('.')[0] or type(error).__name__
        raise CliError(f'--data {path}: not a dataset written by `obb-fabric dataset build` '
                       f'({first})') from error


def _load_predictor(spec: str, device: str, precision: str):
    """Return the predictor `spec` names, or raise CliError saying why it cannot load."""
    try:
        return load_predictor(spec, device, precision)
    except (FileNotFoundError, ValueError, NotImplementedError) as error:
        first = str(error).split('. ')[0]
        raise CliError(f'--model {spec}: {first}') from error


def _bag_paths(items) -> list[pathlib.Path]:
    paths = []
    for item in map(pathlib.Path, items):
        paths.extend(sorted(item.glob('*.mcap')) if item.is_dir() else [item])
    return paths


def _dataset_build(args) -> int:
    bags = _bag_paths(args.bags)
    if not bags:
        print('no .mcap bag given', file=sys.stderr)
        return 2
    spec = fabric_by_name(args.fabric)  # the perception must know the fabric's size
    dataset = build_dataset(bags, fabric=args.fabric, val_fraction=args.val_fraction,
                            test_fraction=args.test_fraction, seed=args.seed,
                            n_points=args.points, fabric_size=(spec.width, spec.height),
                            partial=args.partial)
    dataset.save(args.out)
    print(json.dumps({'out': str(args.out), **dataset.summary()}))
    return 0


def _train(args) -> int:
    from obb_fabric_predictor.checkpoint import load_checkpoint, resolve_device, save_checkpoint
    from obb_fabric_predictor.evaluate import evaluate
    from obb_fabric_predictor.model import parameter_count
    from obb_fabric_predictor.train import train
    device = resolve_device(args.device)
    dataset = _load_dataset(args.data)
    if not len(dataset.trajectory_ids('train')):
        raise CliError(f'--data {args.data}: the train split is empty')
    try:
        init = load_checkpoint(args.init, device)[0] if args.init else None
    except (FileNotFoundError, ValueError) as error:
        raise CliError(f'--init {args.init}: {str(error).split(". ")[0]}') from error
    out = pathlib.Path(args.out)
    if not out.parent.is_dir():
        out.parent.mkdir(parents=True)
        print(f'created folder {out.parent} for --out', file=sys.stderr)
    settings = overrides(TrainConfig, args)
    if args.max_minutes is not None:
        settings['max_seconds'] = 60.0 * args.max_minutes
    try:
        model_config = ModelConfig(**overrides(ModelConfig, args))
        train_config = TrainConfig(**settings)
    except ValueError as error:
        raise CliError(str(error)) from None
    model, history = train(dataset, model_config, train_config, init_model=init, device=device)
    meta = {'data': str(args.data), 'data_summary': dataset.summary(),
            'init': str(args.init) if args.init else None, 'epochs': len(history),
            'best_val_loss': min(h['val_loss'] for h in history),
            'train_seconds': history[-1]['seconds'], 'parameters': parameter_count(model),
            'command': 'obb-fabric ' + ' '.join(sys.argv[1:]),
            'history': [{k: h[k] for k in ('epoch', 'train_loss', 'val_loss', 'seconds')}
                        for h in history]}
    if len(dataset.trajectory_ids('val')):
        from obb_fabric_predictor.checkpoint import LearnedPredictor
        meta['val_metrics'] = evaluate(LearnedPredictor(model.cpu()), dataset, 'val')
    save_checkpoint(args.out, model.cpu(), train_config, meta, weights_dtype=args.weights_dtype)
    print(json.dumps({'out': str(args.out), **{k: meta[k] for k in (
        'epochs', 'best_val_loss', 'train_seconds', 'parameters')},
        'val_metrics': meta.get('val_metrics')}))
    return 0


def _evaluate(args) -> int:
    from obb_fabric_predictor.evaluate import evaluate
    dataset = _load_dataset(args.data)
    if not len(dataset.trajectory_ids(args.split)):
        raise CliError(f'--data {args.data}: the {args.split} split is empty (the dataset has '
                       + ', '.join(f'{k} {len(dataset.trajectory_ids(k))}'
                                   for k in ('train', 'val', 'test')) + ' trajectories)')
    predictors = {name: _load_predictor(name, args.device, args.precision)
                  for name in args.model}
    results = {name: evaluate(p, dataset, args.split) for name, p in predictors.items()}
    if args.candidates:
        data = candidate_set.load(*args.candidates)
        for name, p in predictors.items():
            results[name]['candidates'] = candidate_set.evaluate(p, data)
            results[name]['candidates'].pop('predicted_d_min')
    if args.plot:
        if args.labels and len(args.labels) != len(args.model):
            raise CliError(f'--labels: {len(args.labels)} names for {len(args.model)} models')
        labels = args.labels or [pathlib.Path(n).stem for n in args.model]
        plot_rollouts(dict(zip(labels, predictors.values(), strict=True)), dataset,
                      args.plot, args.split)
    if args.json:
        for name, metrics in results.items():
            print(json.dumps({'model': name, 'split': args.split, **metrics}))
        return 0
    print(f'{args.data} [{args.split}]')
    print(f'{"":34s}' + ''.join(f'{k:>8s}' for k in ('ADE mm', 'FDE mm', 'AIOU', 'FIOU',
                                                     'APCCR', 'FPCCR', 'n')))
    for name, metrics in results.items():
        for kind, m in metrics.items():
            if kind == 'candidates':
                print(f'{pathlib.Path(name).stem[:24]} candidate set: d_min error RMS '
                      f'{m["rms_mm"]:.1f} mm, mean {m["bias_mm"]:+.1f} mm over {m["near"]} '
                      f'candidates near the obstacle ({m["contacts"]} touched; '
                      f'{m["unsafe_cleared"]} of those predicted above {m["threshold_mm"]:.1f} mm)')
                continue
            label = f'{pathlib.Path(name).stem[:24]} {kind}'
            print(f'{label:34s}' + ''.join(f'{m[k]:8.2f}' if k.endswith('mm') else f'{m[k]:8.3f}'
                                           for k in ('ADE_mm', 'FDE_mm', 'AIOU', 'FIOU', 'APCCR',
                                                     'FPCCR')) + f'{m["sequences"]:8d}')
    return 0


def _msd_fit(args) -> int:
    dataset = _load_dataset(args.data)
    init = load_msd(args.init).params if args.init else None
    params, history = fit_msd(dataset, args.trajectories, args.population, args.generations,
                              args.seed, progress=lambda m: print(m, file=sys.stderr), init=init)
    best = min(h[1] for h in history)
    save_params(args.out, params, {
        'data': str(args.data), 'score_mm': best, 'objective': 'rollout ADE + FDE [mm]',
        'search_ranges': SEARCH_RANGES,
        'command': 'obb-fabric ' + ' '.join(sys.argv[1:]), 'history': history})
    print(json.dumps({'out': str(args.out), 'score_mm': best, 'params': params.to_dict()}))
    return 0


def _point_lstm_train(args) -> int:
    from obb_fabric_predictor.evaluate import evaluate
    from obb_fabric_predictor.point_lstm import (
        PointLSTMPredictor,
        save_point_lstm,
        train_point_lstm,
    )
    dataset = _load_dataset(args.data)
    cfg = PointLSTMConfig(**overrides(PointLSTMConfig, args))
    model, history = train_point_lstm(dataset, cfg, args.max_minutes, args.threads,
                                      progress=lambda m: print(m, file=sys.stderr))
    meta = {'data': str(args.data), 'epochs': len(history),
            'best_val_loss': min(h['val_loss'] for h in history),
            'train_seconds': history[-1]['seconds'],
            'parameters': sum(p.numel() for p in model.parameters()),
            'command': 'obb-fabric ' + ' '.join(sys.argv[1:]), 'history': history}
    if len(dataset.trajectory_ids('val')):
        meta['val_metrics'] = evaluate(PointLSTMPredictor(model), dataset, 'val')
    save_point_lstm(args.out, model, meta)
    print(json.dumps({'out': str(args.out), **{k: meta[k] for k in (
        'epochs', 'best_val_loss', 'train_seconds', 'parameters')},
        'val_metrics': meta.get('val_metrics')}))
    return 0


def _candidates_build(args) -> int:
    seeds = range(args.seed, args.seed + args.scenes)
    data = candidate_set.build(seeds, args.fabric, args.workers,
                               progress=lambda m: print(m, file=sys.stderr),
                               physics=args.physics, ranges=args.ranges)
    candidate_set.save(args.out, data)
    print(json.dumps({'out': str(args.out), 'scenes': len(seeds), 'physics': str(data['physics']),
                      'near': int((data['d_min'] < candidate_set.NEAR).sum()),
                      'contacts': int(data['contact'].sum())}))
    return 0


def _bench(args) -> int:
    import torch

    torch.set_num_threads(args.threads)
    model = args.model or str(shipped_checkpoint())
    rows = bench_rollout(load_predictor(model, args.device, args.precision),
                         sizes=args.candidates,
                         repeats=args.repeats)
    if args.json:
        print(json.dumps({'model': model, 'threads': args.threads, 'rows': rows}))
        return 0
    print(f'rollout latency of {model} ({args.threads} threads), median of {args.repeats}')
    for r in rows:
        print(f'{r["candidates"]:5d} candidates x {r["steps"]} steps: batched '
              f'{r["batched_ms"]:9.1f} ms, one at a time {r["one_at_a_time_ms"]:9.1f} ms '
              f'(x{r["speedup"]:.1f}; {r["single_measured"]} run and scaled)')
    return 0


def _data_and_out(parser, out_help: str) -> None:
    """Add the required --data (a dataset npz) and --out of a fitting verb."""
    parser.add_argument('--data', required=True, type=pathlib.Path, help='dataset npz')
    parser.add_argument('--out', required=True, type=pathlib.Path, help=out_help)


def register(subparsers, bench) -> None:
    """Add this package's verbs to `subparsers` and its benchmarks to `bench`."""
    dataset = subparsers.add_parser('dataset', help='OBB datasets for the predictors')
    dataset_verbs = dataset.add_subparsers(dest='dataset_verb', metavar='VERB', required=True)
    build = dataset_verbs.add_parser(
        'build', help='bags -> (p, v, S) sequences through the perception code (npz)')
    build.add_argument('bags', nargs='+', help='MCAP bags, or folders of them (one trajectory '
                       'per bag)')
    build.add_argument('--out', required=True, type=pathlib.Path, help='npz file to write')
    build.add_argument('--fabric', default='A',
                       help="the bags' fabric: A..D with optional size (-M, -L, -S) or tshirt")
    build.add_argument('--val-fraction', type=float, default=0.15,
                       help='share of trajectories for validation')
    build.add_argument('--test-fraction', type=float, default=0.0,
                       help='share of trajectories held out for testing')
    build.add_argument('--seed', type=int, default=0, help='seed of the split')
    build.add_argument('--points', type=int, default=256,
                       help='fabric points kept per frame for the coverage metrics')
    build.add_argument('--partial', choices=PARTIAL_FRAMES, default='drop',
                       help="frames the camera does not see whole: 'drop' them (the paper), or "
                            "'truth': the twin bag's true box (/sim/fabric_obb), so that the "
                            'deceleration and the stop are in the windows')
    build.set_defaults(func=_dataset_build)

    train = subparsers.add_parser('train', help='train OBB-Transformer or OBB-LSTM')
    _data_and_out(train, 'checkpoint to write')
    train.add_argument('--init', type=pathlib.Path, help='checkpoint to fine-tune from')
    train.add_argument('--device', default='cpu', choices=('cpu', 'cuda', 'auto'))
    train.add_argument('--max-minutes', type=float,
                       help='wall-time limit [min] (0: none; sets --max-seconds)')
    train.add_argument('--weights-dtype', default='float16',
                       choices=('float16', 'bfloat16', 'float32'),
                       help='storage type of the weights in the checkpoint')
    # Every field of ModelConfig and TrainConfig is an option (config.py holds their help).
    add_arguments(train.add_argument_group('model (ModelConfig)'), ModelConfig)
    add_arguments(train.add_argument_group('training (TrainConfig)'), TrainConfig)
    train.set_defaults(func=_train)

    evaluate = subparsers.add_parser('evaluate', help='Table II metrics of a predictor')
    evaluate.add_argument('--model', required=True, nargs='+',
                          help="checkpoint paths (OBB or PointLSTM), 'rigid', 'physics[:FABRIC]' "
                               "or 'msd[:FILE]' (one row each)")
    evaluate.add_argument('--data', required=True, type=pathlib.Path, help='dataset npz')
    evaluate.add_argument('--split', default='test', choices=('train', 'val', 'test'))
    evaluate.add_argument('--device', default='cpu', choices=('cpu', 'cuda', 'auto'))
    evaluate.add_argument('--precision', default='float32', choices=PRECISIONS,
                          help='layers of a learned model in float32 or bfloat16')
    evaluate.add_argument('--json', action='store_true', help='print one JSON object per model')
    evaluate.add_argument('--plot', type=pathlib.Path,
                          help='write a Fig. 8-like figure of the first trajectory (PNG)')
    evaluate.add_argument('--labels', nargs='+',
                          help="the figure's panel titles, one per --model (lettered (a), "
                               '(b), ... by the figure; default: the file names)')
    evaluate.add_argument('--candidates', type=pathlib.Path, nargs='+',
                          help='candidate sets (`candidates build`; several: their scenes '
                               'together): add their d_min figures')
    evaluate.set_defaults(func=_evaluate)

    msd = subparsers.add_parser('msd', help='the mass-spring-damper sheet predictor')
    msd_verbs = msd.add_subparsers(dest='msd_verb', metavar='VERB', required=True)
    fit = msd_verbs.add_parser('fit', help='fit its parameters on training rollouts (seeded)')
    _data_and_out(fit, 'parameter JSON to write')
    fit.add_argument('--trajectories', type=int, default=16,
                     help='training trajectories the objective runs over')
    fit.add_argument('--population', type=int, default=16, help='parameter sets per generation')
    fit.add_argument('--generations', type=int, default=8)
    fit.add_argument('--seed', type=int, default=0)
    fit.add_argument('--init', type=pathlib.Path,
                     help='an earlier fit (parameter JSON) that joins generation 0')
    fit.set_defaults(func=_msd_fit)

    point = subparsers.add_parser('point-lstm', help='the PointLSTM point-cloud predictor')
    point_verbs = point.add_subparsers(dest='point_verb', metavar='VERB', required=True)
    ptrain = point_verbs.add_parser('train', help='train on the fabric points of a dataset')
    _data_and_out(ptrain, 'checkpoint to write')
    ptrain.add_argument('--max-minutes', type=float, default=0.0,
                        help='wall-time limit [min] (0: none)')
    ptrain.add_argument('--threads', type=int, default=1, help='torch CPU threads')
    # Every field of PointLSTMConfig is an option (point_lstm.py holds their help).
    add_arguments(ptrain.add_argument_group('PointLSTM (PointLSTMConfig)'), PointLSTMConfig)
    ptrain.set_defaults(func=_point_lstm_train)

    cands = subparsers.add_parser('candidates', help='candidate-set evaluation of d_min')
    cand_verbs = cands.add_subparsers(dest='candidates_verb', metavar='VERB', required=True)
    cbuild = cand_verbs.add_parser('build', help='held-out scenes: every grid candidate '
                                   'executed in the twin, its observed d_min')
    cbuild.add_argument('--out', required=True, type=pathlib.Path, help='npz to write')
    cbuild.add_argument('--scenes', type=int, default=8)
    cbuild.add_argument('--seed', type=int, default=2100, help='seed of the first scene')
    cbuild.add_argument('--fabric', default='A')
    cbuild.add_argument('--workers', type=int, default=1, help='processes')
    cbuild.add_argument('--physics', help="the twin's cloth model (default: the twin's)")
    cbuild.add_argument('--ranges', default='paper',
                        help="the scenes' obstacle ranges: a name of candidate_set.SCENE_RANGES "
                             "('paper', 'v2', 'v2_goal')")
    cbuild.set_defaults(func=_candidates_build)

    predictor = bench.add_parser('predictor', help='rollout latency, batched vs one at a time')
    predictor.add_argument('--model', help="checkpoint, 'rigid' or 'physics' (default: the "
                           'shipped checkpoint)')
    predictor.add_argument('--candidates', type=int, nargs='+', default=[25, 1000])
    predictor.add_argument('--repeats', type=int, default=5)
    predictor.add_argument('--threads', type=int, default=2, help='torch CPU threads')
    predictor.add_argument('--device', default='cpu', choices=('cpu', 'cuda', 'auto'))
    predictor.add_argument('--precision', default='float32', choices=PRECISIONS,
                           help='layers of a learned model in float32 or bfloat16')
    predictor.add_argument('--json', action='store_true')
    predictor.set_defaults(func=_bench)
