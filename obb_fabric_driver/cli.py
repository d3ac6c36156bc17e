"""Verbs of obb_fabric_driver for the `obb-fabric` CLI: `fake-rc8` and `bench driver`."""

from obb_fabric_driver.bench import run_bench
from obb_fabric_driver.bridge_params import CELL_STREAM_MODE
from obb_fabric_driver.cycle_clock import CYCLE_S
from obb_fabric_driver.fake_rc8 import add_arguments, serve


def _fake_rc8(args) -> int:
    return serve(args)


def _bench(args) -> int:
    return run_bench(args)


def register(subparsers, bench) -> None:
    """Add this package's verbs to `subparsers` and its benchmarks to `bench`."""
    fake = subparsers.add_parser('fake-rc8', help='run a fake DENSO RC8 b-CAP controller')
    add_arguments(fake)
    fake.set_defaults(func=_fake_rc8)
    driver = bench.add_parser('driver', help='8 ms slave-mode streaming to the strict fake_rc8: '
                              'aborted streams, cycle period p50/p99/max and missed cycles vs. '
                              'a sleep-paced baseline; --soak, --fuzz')
    driver.add_argument('--seconds', type=float, default=10.0,
                        help='streaming time [s] (2 s at least: the 0.8 m out-and-back path '
                        'must stay under the 1.5 m/s limit)')
    driver.add_argument('--baseline-seconds', type=float, default=10.0,
                        help='streaming time of the baseline [s] (2 s at least, as --seconds)')
    driver.add_argument('--cycle', type=float, default=CYCLE_S, help='control cycle [s]')
    driver.add_argument('--transport', choices=('tcp', 'udp'), default='tcp')
    driver.add_argument('--streams', type=int, default=3,
                        help='streams per row (each --seconds long) [count]')
    driver.add_argument('--soak', type=float, default=0.0, nargs='?', const=600.0,
                        help='stream back to back for this long [s] (default 600 = 10 min)')
    driver.add_argument('--stream-mode', choices=('sync', 'buffered'), default=CELL_STREAM_MODE,
                        help="bridge stream mode of the soak (default: the bridge node's, "
                        f'{CELL_STREAM_MODE})')
    driver.add_argument('--buffer-lead', type=int, default=None,
                        help='poses the buffered bridge keeps queued [count] (default: the '
                        "bridge's default)")
    driver.add_argument('--wakeup', type=float, default=0.0,
                        help="instead: this machine's wakeup lateness for a thread sleeping to "
                        '2 ms deadlines, for this long [s] (with --realtime: SCHED_FIFO)')
    driver.add_argument('--fuzz', type=int, default=0,
                        help='instead: this many fuzzed inputs to the codec and a fake')
    driver.add_argument('--realtime', action='store_true',
                        help='run bridge and fake SCHED_FIFO, as on a controller PC')
    driver.set_defaults(func=_bench)
