"""Run ``headadapt`` through its real entry point inside a test."""

import pytest

from headadapt_cli.cli import main


def run(capsys, *args):
    """``headadapt ARGS``: (exit code, stdout, stderr)."""
    with pytest.raises(SystemExit) as exit_:
        main([str(a) for a in args])
    out = capsys.readouterr()
    return exit_.value.code, out.out, out.err


def run_cli(*args, **kwargs):
    """``python -m headadapt_cli ARGS`` in a process of its own (``subprocess.run`` keywords
    such as ``cwd`` and ``env`` pass through): its CompletedProcess, text captured."""
    import subprocess
    import sys

    return subprocess.run([sys.executable, "-m", "headadapt_cli", *map(str, args)],
                          capture_output=True, text=True, **kwargs)
