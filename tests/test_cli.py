"""The click layer: one error boundary, --traceback."""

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
