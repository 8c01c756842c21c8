"""The `nao-lab` command line: a thin dispatcher.

Each subcommand lives in its own module under ``nao_lab.commands`` with two functions,
``add_parser(subparsers)`` and ``run(args) -> int``. This module parses, sets up logging,
calls the subcommand, and turns every :class:`NaoLabError` into a clear message and exit
code 2, never a traceback.
"""

from __future__ import annotations

import argparse
import importlib
import logging
import os
import sys

from nao_lab.errors import NaoLabError

#: Subcommand modules, in the order `nao-lab --help` lists them.
COMMAND_MODULES: tuple[str, ...] = (
    "nao_lab.commands.simulate",
    "nao_lab.commands.check_gait",
    "nao_lab.commands.plan_gait",
    "nao_lab.commands.analyze_gains",
    "nao_lab.commands.run_trial",
    "nao_lab.commands.bench",
    "nao_lab.commands.sweep",
    "nao_lab.commands.calibrate",
    "nao_lab.commands.calibrate_intrinsics",
    "nao_lab.commands.track",
    "nao_lab.commands.fake_naoqi",
    "nao_lab.commands.dashboard",
    "nao_lab.commands.replay",
    "nao_lab.commands.report",
    "nao_lab.commands.recover",
)


class _ArgumentParser(argparse.ArgumentParser):
    """argparse that exits with code 2 and a one-line hint (argparse's own convention)."""

    def error(self, message: str) -> None:  # noqa: D102 - argparse API
        self.print_usage(sys.stderr)
        self.exit(2, f"{self.prog}: error: {message}\n")


def build_parser() -> argparse.ArgumentParser:
    """The argument parser with every subcommand registered."""
    parser = _ArgumentParser(prog="nao-lab", description=__doc__.splitlines()[0])
    parser.add_argument("-v", "--verbose", action="store_true", help="log debug messages to stderr")
    subparsers = parser.add_subparsers(dest="command", metavar="COMMAND", parser_class=_ArgumentParser)
    for module_name in COMMAND_MODULES:
        importlib.import_module(module_name).add_parser(subparsers)
    return parser


def main(argv: list[str] | None = None) -> int:
    """Entry point of the `nao-lab` console script. Returns the process exit code."""
    parser = build_parser()
    args = parser.parse_args(argv)
    logging.basicConfig(
        level=logging.DEBUG if args.verbose else logging.WARNING,
        format="%(levelname)s %(name)s: %(message)s",
    )
    if args.command is None:
        parser.print_help()
        return 0
    try:
        return int(args.run(args) or 0)
    except NaoLabError as error:
        print(f"nao-lab {args.command}: error: {error}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"nao-lab {args.command}: interrupted", file=sys.stderr)
        return 130
    except BrokenPipeError:  # `nao-lab replay ... | head`: the reader left; say nothing more
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())
        return 1


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
