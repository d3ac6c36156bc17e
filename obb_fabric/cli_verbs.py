"""Verbs of the shared package for the `obb-fabric` CLI: bring-up and bag inspection."""


def register(subparsers, bench) -> None:
    """Add this package's verbs to `subparsers` and its benchmarks to `bench`."""
    bringup = subparsers.add_parser(
        'bringup', help='start the node graph (digital twin, bag replay or live cell)')
    mode = bringup.add_mutually_exclusive_group(required=True)
    mode.add_argument('--sim', action='store_true', help='the digital twin cell (with fake RC8)')
    mode.add_argument('--bag', metavar='BAG', help='replay a recorded MCAP bag instead')
    mode.add_argument('--live', action='store_true', help='a real camera driver and RC8')
    bringup.add_argument('--processes', action='store_true',
                         help='one OS process per node (default: all in this process)')
    bringup.add_argument('--duration', type=float, metavar='S',
                         help='stop after S seconds (default: until Ctrl-C)')
    bringup.add_argument('-p', '--param', action='append', default=[], metavar='NODE:NAME:=VALUE',
                         help='override a parameter of one node, e.g. bag_player:rate:=2.0')
    bringup.set_defaults(func=_bringup)

    info = subparsers.add_parser('bag-info', help='list the topics, types, QoS and counts of a bag')
    info.add_argument('bag', metavar='BAG')
    info.set_defaults(func=_bag_info)


def _bringup(args) -> int:
    from obb_fabric.bringup import MODES, run_in_process, run_processes
    mode = 'sim' if args.sim else 'live' if args.live else 'bag'
    overrides = list(args.param)
    if args.bag:
        overrides.insert(0, f'bag_player:bag_path:={args.bag}')
    runner = run_processes if args.processes else run_in_process
    print(f'bring-up {mode}: {", ".join(MODES[mode])}')
    return runner(MODES[mode], overrides, args.duration)


def _bag_info(args) -> int:
    import collections

    from obb_fabric.bag import BagError, BagReader
    reader = BagReader(args.bag)
    counts, first, last = collections.Counter(), {}, {}
    error = ''
    try:
        for topic, _, _, log_time in reader.raw_messages():
            counts[topic] += 1
            first.setdefault(topic, log_time)
            last[topic] = log_time
    except BagError as exc:
        error = str(exc)
    for topic, info in sorted(reader.channels().items()):
        n = counts[topic]
        span = (last.get(topic, 0) - first.get(topic, 0)) / 1e9
        rate = (n - 1) / span if n > 1 and span > 0 else 0.0
        print(f'{topic:28s} {info["type"]:40s} {info["qos"]:8s} {n:6d} msgs {rate:7.1f} Hz')
    if error:
        print(f'error: {error}')
        return 1
    return 0
