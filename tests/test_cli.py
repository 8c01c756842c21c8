"""The command line's dispatcher: `nao-lab --help` imports no subcommand and no SDK, each
subcommand's help line is declared once, and a misspelt word gets the closest one."""

from __future__ import annotations

import argparse
import importlib
import json
import subprocess
import sys

import pytest

from nao_lab import cli

#: What `nao-lab --help` and `import nao_lab` must not load: the subcommands, the optional
#: SDKs and the heavy libraries behind them.
HEAVY = ("qi", "mujoco", "pinocchio", "cv2", "fastapi", "matplotlib", "scipy")


def _modules_after(code: str) -> set[str]:
    """The modules a fresh interpreter holds after running ``code``."""
    script = f"import sys, json, contextlib, io\n{code}\nprint(json.dumps(sorted(sys.modules)))"
    result = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, timeout=120)
    assert result.returncode == 0, result.stderr
    return set(json.loads(result.stdout.strip().splitlines()[-1]))


def test_import_nao_lab_loads_no_optional_sdk():
    loaded = _modules_after("import nao_lab")
    assert not loaded & set(HEAVY), loaded & set(HEAVY)


def test_help_imports_no_subcommand_and_lists_them_all():
    code = (
        "from nao_lab.cli import main\n"
        "with contextlib.redirect_stdout(io.StringIO()) as out:\n"
        "    try:\n        main(['--help'])\n    except SystemExit:\n        pass\n"
        "sys.stderr.write(out.getvalue())"
    )
    loaded = _modules_after(code)
    assert not {name for name in loaded if name.startswith("nao_lab.commands.")}, "a subcommand was imported for --help"
    assert not loaded & set(HEAVY), loaded & set(HEAVY)
    help_text = subprocess.run([sys.executable, "-m", "nao_lab.cli", "--help"], capture_output=True, text=True, timeout=60).stdout
    for name in cli.COMMANDS:
        assert name in help_text
    assert "global-position tracking" in help_text


def test_running_a_subcommand_imports_only_that_one():
    loaded = _modules_after("from nao_lab.cli import build_parser\nbuild_parser(only='analyze-gains')")
    commands = {name for name in loaded if name.startswith("nao_lab.commands.") and name != "nao_lab.commands"}
    assert commands <= {"nao_lab.commands.analyze_gains", "nao_lab.commands.common", "nao_lab.commands.progress"}, commands


@pytest.mark.parametrize("name", list(cli.COMMANDS))
def test_each_module_registers_its_own_command_with_the_tables_help(name):
    parser = cli.build_parser(only=name)
    subparsers = next(action for action in parser._actions if isinstance(action, argparse._SubParsersAction))
    assert set(subparsers.choices) == set(cli.COMMANDS)
    helps = {action.dest: action.help for action in subparsers._choices_actions}
    assert helps[name] == cli.COMMANDS[name][1]
    assert len(subparsers.choices[name]._actions) > 1, "the command registered its arguments"
    assert importlib.import_module(cli.COMMANDS[name][0]).add_parser  # the module the table names


@pytest.mark.parametrize("argv, hint", [(["simulat"], "did you mean simulate?"), (["simulate", "--durration", "3"], "did you mean --duration?")])
def test_a_misspelt_word_names_the_closest_one(argv, hint, capsys):
    with pytest.raises(SystemExit) as stop:
        cli.main(argv)
    assert stop.value.code == 2
    err = capsys.readouterr().err
    assert hint in err and "Traceback" not in err
