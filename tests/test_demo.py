"""`headadapt demo` (`make demo`'s pipeline) on a small simulated set, Baxter's and a JACO's:
ingest, index, adapt, report — through the command's real entry point."""

import json

from entry import run

from headadapt_cli.sim.simulate import SimulateOptions, simulate


def test_demo_pipeline_writes_runs_and_report(tmp_path, capsys):
    src = tmp_path / "logs"
    simulate(src / "bottle", SimulateOptions(task="bottle", demos=2, tracks=("moving",),
                                             formats=("mcap",), seed=4))
    # a JACO beside a wheelchair, its kinova-ros topics in a ROS 1 bag
    simulate(src / "jaco-book", SimulateOptions(task="book", robot="jaco", demos=2,
                                                tracks=("static",), formats=("bag",), seed=5))
    out_dir = tmp_path / "out"
    # two task folders in two processes: each task's lines together, the rows in task order
    code, out, err = run(capsys, "demo", src, "-o", out_dir, "--jobs", "2")
    assert code == 0, err
    assert "report/index.html" in out and "[bottle] adapt" in err and "[jaco-book] adapt" in err
    table = [line.split() for line in out.splitlines() if line.startswith(("book", "bottle"))]
    assert [row[:3] for row in table] == [["bottle", "moving", "baxter"],
                                          ["book", "static", "jaco"]]
    assert [row[-1] for row in table] == ["pass", "pass"]
    # the person check's column: the JACO run keeps clear; seed 4's bottle approach leaves the
    # 30° contact cone near the lips, and the demo writes it flagged where adapt would refuse it
    assert table[1][7] == "ok" and table[0][7] != "ok"
    run_dir = out_dir / "bottle" / "runs" / "moving"
    summary = json.loads((run_dir / "summary.json").read_text())
    assert summary["task_metrics"]["head"] == "truth"
    assert (run_dir / "joints.csv").exists() and (run_dir / "trajectory.mcap").exists()
    # every run's figures are drawn once, in the report
    assert not list(run_dir.glob("*.png"))
    assert list((out_dir / "report" / "figures").rglob("*.png"))
    jaco_run = out_dir / "jaco-book" / "runs" / "static"
    assert json.loads((jaco_run / "summary.json").read_text())["robot"]["name"] == "jaco"
    assert (jaco_run / "joints.csv").read_text().startswith("time,j2s6s200_joint_1,")
    assert (out_dir / "report" / "index.html").stat().st_size > 10_000
    # a second demo into the same folder replaces what the first wrote, and a file of the
    # user's beside the runs stays
    (out_dir / "notes.txt").write_text("mine")
    code, _, err = run(capsys, "-q", "demo", src, "-o", out_dir)
    assert code == 0, err
    assert (out_dir / "notes.txt").read_text() == "mine" and err == ""


def test_demo_refuses_a_folder_without_tasks(tmp_path, capsys):
    code, _, err = run(capsys, "demo", tmp_path, "-o", tmp_path / "out")
    assert code == 1 and "no task folders" in err and len(err.strip().splitlines()) == 1
