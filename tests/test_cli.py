"""The click layer: one error boundary, --traceback, a --help that imports no command."""

import importlib
import subprocess
import sys

import pytest
from entry import run

from headadapt_cli.cli import main
from headadapt_cli.errors import InputError


def test_an_error_is_one_line_or_with_traceback_the_exception(tmp_path, capsys):
    missing = tmp_path / "none.parquet"
    code, _, err = run(capsys, "index", missing, "-o", tmp_path / "x.index")
    assert code == 1 and len(err.strip().splitlines()) == 1 and str(missing) in err
    with pytest.raises(InputError, match="none.parquet"):
        main(["--traceback", "index", str(missing), "-o", str(tmp_path / "x.index")])
    # the option is the group's: an argument that merely reads '--traceback' is not it
    code, _, err = run(capsys, "index", tmp_path / "--traceback", "-o", tmp_path / "y.index")
    assert code == 1 and "Traceback" not in err


def test_help_lists_every_command_with_its_own_summary_without_importing_it():
    from headadapt_cli.cli import COMMANDS, SUMMARIES

    assert set(SUMMARIES) == set(COMMANDS)
    for name, module in COMMANDS.items():
        command = importlib.import_module(f"headadapt_cli.commands.{module}").command
        assert SUMMARIES[name] == command.get_short_help_str(1000), name
    probe = ("import sys; from headadapt_cli.cli import main\n"
             "try:\n    main(['--help'])\nexcept SystemExit:\n    pass\n"
             "print(sorted(m for m in sys.modules if m.startswith(('numpy', 'headadapt_cli.c'))))")
    r = subprocess.run([sys.executable, "-c", probe], capture_output=True, text=True, check=True)
    assert "sample-logs" in r.stdout and "Simulate the committed" in r.stdout
    assert r.stdout.splitlines()[-1] == "['headadapt_cli.cli', 'headadapt_cli.commands']"
