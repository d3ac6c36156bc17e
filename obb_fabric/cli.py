"""The user CLI `obb-fabric`: one entry point, verbs contributed by each package.

Each package's `cli.py` has `register(subparsers, bench)`, which adds its verbs to `subparsers`
and its benchmarks to `bench` (the verbs of `obb-fabric bench`); a parser sets
`func(args) -> int`. Heavy imports (torch, open3d, rclpy) happen inside the verbs, so
`obb-fabric --help` stays fast.
"""

import argparse
import importlib
import sys

from obb_fabric import __version__

#: Modules that contribute verbs, in the order their verbs appear in --help.
VERB_MODULES = (
    'obb_fabric.cli_verbs',
    'obb_fabric_sim.cli',
    'obb_fabric_perception.cli',
    'obb_fabric_predictor.cli',
    'obb_fabric_planner.cli',
    'obb_fabric_driver.cli',
)


def build_parser() -> argparse.ArgumentParser:
    """Build the argument parser with every package's verbs."""
    parser = argparse.ArgumentParser(
        prog='obb-fabric',
        description='Collision-free transport of hanging fabric: perception, prediction, '
        'planning, the DENSO bridge and the digital twin.',
    )
    parser.add_argument('--version', action='version', version=f'obb-fabric {__version__}')
    subparsers = parser.add_subparsers(dest='verb', metavar='VERB')
    version = subparsers.add_parser('version', help='print the version and exit')
    version.set_defaults(func=lambda args: print(f'obb-fabric {__version__}') or 0)
    bench_parser = subparsers.add_parser(
        'bench', help='benchmarks: each measures the project against its baseline in one run')
    bench = bench_parser.add_subparsers(dest='bench', metavar='BENCH', required=True)
    for name in VERB_MODULES:
        importlib.import_module(name).register(subparsers, bench)
    return parser


def main(argv=None) -> int:
    """Run the CLI; returns the process exit code."""
    parser = build_parser()
    args = parser.parse_args(argv)
    if not getattr(args, 'func', None):
        parser.print_help()
        return 2
    try:
        return int(args.func(args) or 0)
    except KeyboardInterrupt:
        return 130


if __name__ == '__main__':
    sys.exit(main())
