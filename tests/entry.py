"""Run ``headadapt`` through its real entry point inside a test."""

import contextlib
import io
import subprocess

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
    import sys

    return subprocess.run([sys.executable, "-m", "headadapt_cli", *map(str, args)],
                          capture_output=True, text=True, **kwargs)


def run_main(*args):
    """``headadapt ARGS`` through the same entry point in this process (no process start-up,
    no imports paid again): a CompletedProcess like :func:`run_cli`'s."""
    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        with pytest.raises(SystemExit) as exit_:
            main([str(a) for a in args])
    code = exit_.value.code
    return subprocess.CompletedProcess(list(args), 0 if code is None else code,
                                       out.getvalue(), err.getvalue())
