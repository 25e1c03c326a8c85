"""`headadapt demo` (`make demo`'s pipeline) on a small simulated set, Baxter's and a JACO's:
ingest, index, adapt, report — through the command's real entry point, one run shared by the
tests of this module."""

import json
import os
import shutil

import pytest
from entry import run, run_cli

from headadapt_cli.sim.simulate import SimulateOptions, simulate


@pytest.fixture(scope="module")
def demo(tmp_path_factory):
    """Two task folders (bottle on Baxter, two tracks; book on a JACO, one track) through
    ``headadapt demo --jobs 2``: (source folder, output folder, stdout, stderr)."""
    root = tmp_path_factory.mktemp("demo")
    src = root / "logs"
    simulate(src / "bottle", SimulateOptions(task="bottle", demos=2, tracks=("moving", "static"),
                                             formats=("mcap",), seed=4))
    # a JACO beside a wheelchair, its kinova-ros topics in a ROS 1 bag
    simulate(src / "jaco-book", SimulateOptions(task="book", robot="jaco", demos=2,
                                                tracks=("static",), formats=("bag",), seed=5))
    out_dir = root / "out"
    # two task folders in two processes: each job's lines together, the rows in task order
    r = run_cli("-v", "demo", src, "-o", out_dir, "--jobs", "2",
                env={**os.environ, "MPLBACKEND": "Agg"})
    assert r.returncode == 0, r.stderr
    return src, out_dir, r.stdout, r.stderr


def _table(out: str) -> list[list[str]]:
    return [line.split() for line in out.splitlines() if line.startswith(("book", "bottle"))]


def test_demo_prints_one_row_per_run_in_task_order(demo):
    _, _, out, err = demo
    assert "report/index.html" in out and "[bottle] adapt" in err and "[jaco-book] adapt" in err
    table = _table(out)
    assert [row[:3] for row in table] == [["bottle", "moving", "baxter"],
                                          ["bottle", "static", "baxter"],
                                          ["book", "static", "jaco"]]
    assert [row[8] for row in table] == ["pass", "pass", "pass"]     # the method's task metric
    # the person check's column: every run keeps clear, seed 4's bottle approach too (it reaches
    # the lips inside the cone around the selected demonstration's own approach)
    assert [row[7] for row in table] == ["ok", "ok", "ok"]


def test_demo_runs_the_baselines_on_one_track_per_task(demo):
    _, out_dir, out, _ = demo
    header = next(line for line in out.splitlines() if line.startswith("task"))
    assert "replay hold mm / task" in header and "dmp hold mm / task" in header
    table = _table(out)
    # bottle: on its moving track only; the JACO's book task has a static track alone: on it
    cells = {tuple(row[:2]): row[10:] for row in table}
    for key in (("bottle", "moving"), ("book", "static")):
        replay, dmp = cells[key][:3], cells[key][3:]            # hold mm / task verdict
        assert replay[1:] == ["/", "FAIL"] and dmp[1] == "/" and dmp[2] in ("pass", "FAIL")
        assert float(replay[0]) > float(table[0][9] if key[0] == "bottle" else table[2][9])
    assert cells[("bottle", "static")] == ["-", "-"]
    for task, track, has in (("bottle", "moving", True), ("bottle", "static", False),
                             ("jaco-book", "static", True)):
        assert (out_dir / task / "runs" / track / "baselines" / "dmp" / "summary.json")\
            .exists() == has


def test_demo_writes_the_runs(demo):
    _, out_dir, _, _ = demo
    run_dir = out_dir / "bottle" / "runs" / "moving"
    summary = json.loads((run_dir / "summary.json").read_text())
    assert summary["task_metrics"]["head"] == "truth"
    assert (run_dir / "joints.csv").exists() and (run_dir / "trajectory.mcap").exists()
    jaco_run = out_dir / "jaco-book" / "runs" / "static"
    assert json.loads((jaco_run / "summary.json").read_text())["robot"]["name"] == "jaco"
    assert (jaco_run / "joints.csv").read_text().startswith("time,j2s6s200_joint_1,")


def test_demo_report_draws_every_figure_once_as_png(demo):
    _, out_dir, _, _ = demo
    # every run's figures are drawn once, in the report, as PNG (no SVG: the page embeds PNGs)
    assert not list((out_dir / "bottle" / "runs" / "moving").glob("*.png"))
    report = out_dir / "report"
    metrics = json.loads((report / "metrics.json").read_text())
    assert [r["path"].split("/")[-1] for r in metrics["runs"]] == ["moving", "static", "static"]
    for r in metrics["runs"]:
        assert r["figures"] and all(f.endswith(".png") for f in r["figures"])
        for f in r["figures"]:
            assert (report / f).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert not list(report.rglob("*.svg"))
    # the baselines' figure beside the runs that have them, only
    assert [any(f.endswith("/baselines.png") for f in r["figures"]) for r in metrics["runs"]] \
        == [True, False, True]
    page = (report / "index.html").read_text()
    assert page.count("<img ") == sum(len(r["figures"]) for r in metrics["runs"]) + 1
    assert ">SVG</a>" not in page and page.count(">PNG</a>") == page.count("<img ")


def test_demo_draws_each_run_where_it_was_adapted(demo):
    """The workers draw each run's figures as soon as it is adapted; the report only writes
    them: the same bytes as drawn here from the run's folder, the kernels compiled by one
    process."""
    from headadapt_cli.report.figures import FIGURES, FigureOptions, render
    from headadapt_cli.report.run import load_run

    _, out_dir, _, err = demo
    assert "report: 3 of 3 run(s) drawn before" in err
    assert "drawing the figures of" not in err
    assert err.count("compiling the kinematics solver") <= 1
    assert "[jaco-book] ingested: " in err and "[bottle] track 'static' adapted and drawn: " in err
    run_dir = out_dir / "bottle" / "runs" / "static"
    metrics = json.loads((out_dir / "report" / "metrics.json").read_text())
    entry = next(r for r in metrics["runs"] if r["path"] == str(run_dir))
    run = load_run(run_dir, entry["label"])
    kinds = {k.key: k for k in FIGURES}
    for key in ("selection", "phase"):        # two of the cheapest to draw again
        png, _ = render(kinds[key].build(run, FigureOptions(svg=False)), svg=False)
        ours = next(f for f in entry["figures"] if f.endswith(f"/{key}.png"))
        assert (out_dir / "report" / ours).read_bytes() == png


def test_demo_warms_both_halves_of_the_kernels_before_any_run(demo):
    """The IK and person check kernels are compiled (or loaded) by two warm-up jobs, the second
    on the first task ingested, and no run starts before both are done."""
    _, _, _, err = demo
    lines = err.splitlines()

    def at(text: str) -> list[int]:
        return [i for i, line in enumerate(lines) if text in line]

    starts = at("start: run ")
    assert len(starts) == 3
    ik, person = at("IK kernels compiled or loaded"), at("person check kernels compiled or loaded")
    assert len(ik) == len(person) == 1 and max(ik + person) < min(starts)
    assert at("start: ingest ")[0] < at("start: warm person")[0]


def test_a_second_demo_replaces_only_what_headadapt_wrote(demo, tmp_path, capsys):
    src, out_dir, _, _ = demo
    out = tmp_path / "out"
    shutil.copytree(out_dir, out)
    (out / "notes.txt").write_text("mine")
    one = tmp_path / "one"            # the JACO's folder alone, into the same output
    one.mkdir()
    (one / "jaco-book").symlink_to(src / "jaco-book")
    stale = out / "jaco-book" / "runs" / "static" / "joints.csv"
    before = stale.stat().st_mtime_ns
    code, _, err = run(capsys, "-q", "demo", one, "-o", out)
    assert code == 0, err
    assert err == "" and (out / "notes.txt").read_text() == "mine"
    assert stale.stat().st_mtime_ns != before
    assert (out / "bottle" / "runs" / "moving" / "summary.json").exists()
    assert len(json.loads((out / "report" / "metrics.json").read_text())["runs"]) == 1


def test_demo_refuses_a_folder_without_tasks(tmp_path, capsys):
    code, _, err = run(capsys, "demo", tmp_path, "-o", tmp_path / "out")
    assert code == 1 and "no task folders" in err and len(err.strip().splitlines()) == 1
