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

import nao_lab
from nao_lab.errors import NaoLabError

#: Each subcommand: its module and its line in `nao-lab --help`, in the order the help lists
#: them. The help is declared here, not in the module, so that `nao-lab --help` (and a
#: subcommand's own parsing) imports no module but the one that runs.
COMMANDS: dict[str, tuple[str, str]] = {
    "simulate": ("nao_lab.commands.simulate", "walk the kinematic mock robot under the IK-adapted controller"),
    "check-gait": ("nao_lab.commands.check_gait", "check a gait's joint limits, ZMP, flat stance and impact invariance"),
    "plan-gait": ("nao_lab.commands.plan_gait", "optimise a gait (M = 6 Bezier) under joint, ZMP, friction and impact-invariance constraints"),
    "analyze-gains": ("nao_lab.commands.analyze_gains", "check Kp, Kd against the paper's stability conditions (no simulation)"),
    "run-trial": ("nao_lab.commands.run_trial", "run a trial: camera -> tags -> p_b -> controller -> robot, logged to MCAP"),
    "bench": ("nao_lab.commands.bench", "measure vision, IK, loop lateness and latency on this machine"),
    "sweep": ("nao_lab.commands.sweep", "run simulated trials over a grid or a seeded sample of config values"),
    "calibrate": ("nao_lab.commands.calibrate", "calibrate the camera to the floor from reference markers"),
    "calibrate-intrinsics": ("nao_lab.commands.calibrate_intrinsics", "camera intrinsics from a chessboard or ChArUco image set"),
    "track": ("nao_lab.commands.track", "track the foot tags in a video or image folder"),
    "fake-naoqi": ("nao_lab.commands.fake_naoqi", "run a NAOqi emulator (ALMotion, ALMemory, ...) backed by the kinematic mock"),
    "dashboard": ("nao_lab.commands.dashboard", "serve the browser dashboard: the recorded trials, their plots and camera frames"),
    "replay": ("nao_lab.commands.replay", "a trial's metrics and figures from its MCAP log (also a log cut short by a crash)"),
    "report": ("nao_lab.commands.report", "overlay several trials (x_b - x_d, footholds) and tabulate them, from their logs"),
    "recover": ("nao_lab.commands.recover", "re-write a trial log cut short by a crash as a valid, indexed MCAP file"),
}
#: Subcommand modules, in the order `nao-lab --help` lists them.
COMMAND_MODULES: tuple[str, ...] = tuple(module for module, _ in COMMANDS.values())


def _closest_hint(parser: argparse.ArgumentParser, message: str) -> str:
    """ " (did you mean X?)" for a misspelt subcommand or option, else ""."""
    import difflib
    import re

    choice = re.search(r"invalid choice: '([^']*)'", message)
    unknown = re.search(r"unrecognized arguments: (\S+)", message)
    if choice:
        word, known = choice.group(1), list(COMMANDS)
    elif unknown:
        word = unknown.group(1).split("=")[0]
        # the options of this parser and of the subcommand parsed (argparse reports the
        # subcommand's leftovers from the top parser)
        parsers = [parser] + [sub for action in parser._actions if isinstance(action, argparse._SubParsersAction) for sub in action.choices.values()]
        known = [option for each in parsers for action in each._actions for option in action.option_strings]
    else:
        return ""
    closest = difflib.get_close_matches(word, known, n=1, cutoff=0.6)
    return f" (did you mean {closest[0]}?)" if closest else ""


class _Subcommands:
    """The subparsers as a command module sees them: its parser gets the help line of
    :data:`COMMANDS`."""

    def __init__(self, subparsers: argparse._SubParsersAction):
        self._subparsers = subparsers

    def add_parser(self, name: str, **kwargs) -> argparse.ArgumentParser:
        return self._subparsers.add_parser(name, help=COMMANDS[name][1], **kwargs)


class _ArgumentParser(argparse.ArgumentParser):
    """argparse that exits with code 2 and a one-line hint (argparse's own convention)."""

    def error(self, message: str) -> None:
        self.print_usage(sys.stderr)
        self.exit(2, f"{self.prog}: error: {message}{_closest_hint(self, message)}\n")


def build_parser(only: str | None = None) -> argparse.ArgumentParser:
    """The argument parser with every subcommand registered; with ``only``, that one in full
    and the others by name and help line alone (their modules are not imported)."""
    parser = _ArgumentParser(prog="nao-lab", description=nao_lab.__doc__.splitlines()[0])
    parser.add_argument("-v", "--verbose", action="store_true", help="log debug messages to stderr")
    subparsers = parser.add_subparsers(dest="command", metavar="COMMAND", parser_class=_ArgumentParser)
    for name, (module_name, help_line) in COMMANDS.items():
        if only is None or name == only:
            importlib.import_module(module_name).add_parser(_Subcommands(subparsers))
        else:
            subparsers.add_parser(name, help=help_line, add_help=False)
    return parser


def _command_in(argv: list[str]) -> str | None:
    """The subcommand ``argv`` names (its first word that is not an option), or None."""
    for word in argv:
        if not word.startswith("-"):
            return word if word in COMMANDS else None
    return None


def main(argv: list[str] | None = None) -> int:
    """Entry point of the `nao-lab` console script. Returns the process exit code."""
    argv = sys.argv[1:] if argv is None else list(argv)
    command = _command_in(argv)
    # only="" names no subcommand: all of them by name and help line alone (--help, an error)
    parser = build_parser(only=command if command is not None else "")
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
