"""`make demo`'s pipeline on a small simulated set: ingest, index, adapt, report."""

import json

from headadapt_cli.demo import main
from headadapt_cli.sim.simulate import SimulateOptions, simulate


def test_demo_pipeline_writes_runs_and_report(tmp_path, capsys):
    src = tmp_path / "logs"
    simulate(src / "bottle", SimulateOptions(task="bottle", demos=2, tracks=("moving",),
                                             formats=("mcap",), seed=4))
    assert main([str(src), str(tmp_path / "out")]) == 0
    out = capsys.readouterr().out
    assert "bottle" in out and "report/index.html" in out
    run = tmp_path / "out" / "bottle" / "runs" / "moving"
    summary = json.loads((run / "summary.json").read_text())
    assert summary["task_metrics"]["head"] == "truth"
    assert (run / "joints.csv").exists() and (run / "trajectory.mcap").exists()
    assert (tmp_path / "out" / "report" / "index.html").stat().st_size > 10_000


def test_demo_refuses_a_folder_without_tasks(tmp_path, capsys):
    assert main([str(tmp_path), str(tmp_path / "out")]) == 1
    assert "no task folders" in capsys.readouterr().err
