"""What a user meets first on the command line: the version, help on every argument, and an
output that cannot be written refused before any work (exit 2 naming the option)."""

import argparse
import subprocess
import sys

import orthodem
from orthodem.service.cli import build_parser, main


def test_version():
    out = subprocess.run([sys.executable, "-m", "orthodem.service.cli", "--version"], capture_output=True,
                         text=True, check=True).stdout
    assert out.strip() == f"orthodem {orthodem.__version__}"


def test_every_argument_has_help():
    parser = build_parser()
    sub = next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction))
    missing = [f"{name} {action.dest}" for name, p in sub.choices.items() for action in p._actions
               if action.help is None and not isinstance(action, argparse._HelpAction)]
    assert missing == []
    assert all(a.help for a in parser._actions if not isinstance(a, (argparse._HelpAction, argparse._SubParsersAction)))


def test_an_output_that_cannot_be_written_is_refused_before_the_run(tmp_path, capsys):
    spec = tmp_path / "spec.json"
    spec.write_text('{"specimen": {"size": 0}}')  # would be refused too: the output is checked first
    assert main(["run", str(spec), "--out", str(tmp_path / "missing" / "r.json"), "--quiet"]) == 2
    err = capsys.readouterr().err
    assert f"--out {tmp_path / 'missing' / 'r.json'}: cannot write there" in err and "specimen" not in err
