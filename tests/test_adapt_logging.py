"""``adapt`` logs what it decided (task and parameters, holds and lagging, unreachable waypoints,
densified steps, the far-head stop) at INFO: shown with ``-v``, hidden without and with ``-q``."""

import json
import re

import pytest
from entry import run
from scenario import moving_head_track, write_demo_index

from headadapt_cli.headtrack import clean_head_track, write_head_track
from headadapt_cli.kinematics import ArmKinematics


@pytest.fixture(scope="module")
def files(tmp_path_factory):
    d = tmp_path_factory.mktemp("adapt_log")
    write_demo_index(d, ArmKinematics("left"))
    # a head partly out of reach (holds, lagging, unreachable waypoints), and one far away
    for name, shift in (("reach", (0.8, 0.6, 0.5)), ("gone", (3.0, 0.0, 0.0))):
        t, T = moving_head_track(shift=shift)
        write_head_track(d / f"{name}.csv", clean_head_track(t, T, name))
    return d


def test_verbose_adapt_logs_its_decisions(files, capsys):
    out = files / "verbose"
    code, _, err = run(capsys, "-v", "adapt", files / "demos.index", files / "reach.csv",
                       "-o", out, "--allow-unreachable", "--no-plots")
    assert code == 0, err
    assert "INFO: task book, left arm: beta 0.1 m/rad, k 1," in err
    assert "INFO: head filter alpha 0.2, restarted after gaps > 0.5 s; control 20 Hz" in err
    holds = re.findall(r"INFO: phase held or slowed from t=([\d.]+) s to t=([\d.]+) s", err)
    lags = re.findall(r"INFO: lagging \(the arm at its speed limits\) from t=([\d.]+) s", err)
    assert holds and lags
    assert all(float(a) <= float(b) for a, b in holds)
    # one line per span, not per step
    summary = json.loads((out / "summary.json").read_text())["metrics"]
    assert len(holds) < summary["phase_hold_s"] * 20
    m = re.search(r"INFO: (\d+) waypoint\(s\) unreachable, the first at t=([\d.]+) s", err)
    assert m and int(m.group(1)) == summary["ik_failures"] > 0
    assert re.search(r"INFO: \d+ control step\(s\) densified \(\d+ pose\(s\) inserted\)", err)
    assert "INFO: plan: " in err and "phase 1.000 reached" in err


def test_far_head_stop_is_logged_before_the_error(files, tmp_path, capsys):
    code, _, err = run(capsys, "-v", "adapt", files / "demos.index", files / "gone.csv",
                       "-o", tmp_path / "o")
    assert code == 3
    lines = err.splitlines()
    start = [i for i, s in enumerate(lines) if "out of the arm's reach; the run stops" in s]
    error = [i for i, s in enumerate(lines) if s.startswith("headadapt: error:")]
    assert len(start) == 1 and len(error) == 1 and start[0] < error[0]
    assert not (tmp_path / "o").exists()


@pytest.mark.parametrize("flag", [None, "-q"])
def test_without_verbose_no_decisions_are_logged(files, tmp_path, flag, capsys):
    out = tmp_path / "run"
    run(capsys, "-v", "adapt", files / "demos.index", files / "gone.csv", "-o", tmp_path / "v")
    flags = [flag] if flag else []        # after a verbose run in the same process
    code, _, err = run(capsys, *flags, "adapt", files / "demos.index", files / "reach.csv",
                       "-o", out, "--allow-unreachable", "--no-plots")
    assert code == 0, err
    assert "INFO" not in err and "phase held" not in err
    assert (out / "summary.json").exists()
    code, _, err = run(capsys, *flags, "adapt", files / "demos.index", files / "gone.csv",
                       "-o", tmp_path / "gone")
    assert code == 3
    assert [s for s in err.splitlines() if s] == [
        s for s in err.splitlines() if s.startswith("headadapt: error:")]
