"""Run ``headadapt`` through its real entry point inside a test."""

import pytest

from headadapt_cli.cli import main


def run(capsys, *args):
    """``headadapt ARGS``: (exit code, stdout, stderr)."""
    with pytest.raises(SystemExit) as exit_:
        main([str(a) for a in args])
    out = capsys.readouterr()
    return exit_.value.code, out.out, out.err
