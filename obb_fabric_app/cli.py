"""The user CLI `obb-fabric`: one entry point, verbs contributed by each package.

Each package's `cli.py` has `register(subparsers, bench)`, which adds its verbs to `subparsers`
and its benchmarks to `bench` (the verbs of `obb-fabric bench`); a parser sets
`func(args) -> int`. Heavy imports (torch, open3d, rclpy) happen inside the verbs, so
`obb-fabric --help` stays fast. The verb modules are imported here, at the top, so that the
layering test sees this module import them (and that none of them imports it back).

Errors: a verb that fails prints one line, `obb-fabric VERB: error: ...`, and exits 1 (a bad
argument: argparse's usage line and 2); `--debug` shows the traceback instead. A verb raises
`obb_fabric.errors.CliError` for the errors it words itself.
"""

import argparse
import re
import sys

from obb_fabric import __version__
from obb_fabric_app import cli_verbs, recorder_bench
from obb_fabric_driver import cli as driver_cli
from obb_fabric_perception import cli as perception_cli
from obb_fabric_planner import cli as planner_cli
from obb_fabric_predictor import cli as predictor_cli
from obb_fabric_sim import cli as sim_cli

#: Modules that contribute verbs, in the order their verbs appear in --help.
VERB_MODULES = (cli_verbs, sim_cli, perception_cli, predictor_cli, planner_cli, driver_cli,
                recorder_bench)


def build_parser() -> argparse.ArgumentParser:
    """Build the argument parser with every package's verbs."""
    parser = argparse.ArgumentParser(
        prog='obb-fabric',
        description='Collision-free transport of hanging fabric: perception, prediction, '
        'planning, the DENSO bridge and the digital twin.',
    )
    parser.add_argument('--version', action='version', version=f'obb-fabric {__version__}')
    parser.add_argument('--debug', action='store_true',
                        help='show the traceback of an error instead of one line')
    subparsers = parser.add_subparsers(dest='verb', metavar='VERB')
    version = subparsers.add_parser('version', help='print the version and exit')
    version.set_defaults(func=lambda args: print(f'obb-fabric {__version__}') or 0)
    bench_parser = subparsers.add_parser(
        'bench', help='benchmarks: each measures the project against its baseline in one run')
    bench = bench_parser.add_subparsers(dest='bench', metavar='BENCH', required=True)
    for module in VERB_MODULES:
        module.register(subparsers, bench)
    _accept_negative_lists(parser)
    return parser


#: A number or a comma-separated list of numbers starting with a minus sign.
_NEGATIVE_VALUES = re.compile(r'^-\d*\.?\d+(e[-+]?\d+)?(,[-+]?\d*\.?\d+(e[-+]?\d+)?)*$', re.I)


def _accept_negative_lists(parser: argparse.ArgumentParser) -> None:
    """Let a value such as `--obstacle -0.13,0.02,-1.35` parse (argparse takes it for an option).

    argparse treats an argument that starts with '-' as an option unless it matches the
    parser's negative-number pattern, which knows single numbers only; no option of ours looks
    like a number, so lists of numbers are values too.
    """
    parser._negative_number_matcher = _NEGATIVE_VALUES
    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction):
            for child in action.choices.values():
                _accept_negative_lists(child)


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
    except Exception as error:  # noqa: BLE001 (every failure becomes one line unless --debug)
        if args.debug:
            raise
        print(f'obb-fabric {args.verb}: error: {error_text(error)}', file=sys.stderr)
        return 1


def error_text(error: BaseException) -> str:
    """Return one line for `error`: its message, with the exception's name where it helps.

    The project's own errors (BagError, CloudInputError, ...) and OSError already say what and
    where; others get their type's name.
    """
    text = ' '.join(str(error).split())
    ours = type(error).__module__.startswith('obb_fabric')
    if (ours or isinstance(error, OSError)) and text:
        return text
    if isinstance(error, KeyError):
        return f'missing entry {text}'
    return f'{type(error).__name__}: {text}' if text else type(error).__name__


if __name__ == '__main__':
    sys.exit(main())
