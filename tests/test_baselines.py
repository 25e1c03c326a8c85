"""Baselines beside the method: the naive replay and the head-frame DMP (adapt --baseline), their
outputs, their figures in the report, and the report's first screen in headless Chromium."""

from __future__ import annotations

import json
import sys
from pathlib import Path

import numpy as np
import pytest
from browser import run_chromium
from entry import run_main
from scenario import write_demo_index

from headadapt_cli.adapt import AdaptSettings
from headadapt_cli.baselines import BASELINES, parse_baselines, run_baselines
from headadapt_cli.errors import UsageError
from headadapt_cli.geometry import pose_distance
from headadapt_cli.index import read_index
from headadapt_cli.kinematics import ArmKinematics
from headadapt_cli.model import HeadTrack
from headadapt_cli.report import checks as chk
from headadapt_cli.tasks import task_params

SAMPLES = Path(__file__).resolve().parents[1] / "sample_logs"
TRACKER = "/head_tracker/pose"
TRUTH = "/sim/head_pose_truth"
RUN_FILES = {"joints.csv", "trajectory.parquet", "trajectory.mcap", "summary.json"}


@pytest.fixture(scope="module")
def kin():
    return ArmKinematics("left")


@pytest.fixture(scope="module")
def index(tmp_path_factory, kin):
    return read_index(write_demo_index(tmp_path_factory.mktemp("baseline_index"), kin, n=1))


@pytest.fixture(scope="module")
def still(index, kin):
    """Both baselines on the first demonstration's own head, held still for 8 s."""
    t = np.arange(0.0, 8.0, 1.0 / 30.0)
    track = HeadTrack(t_s=t, T_base_head=np.tile(index.T_base_head[0, 0], (len(t), 1)),
                      source="still")
    settings = AdaptSettings(params=task_params("book"))
    return {run.name: (run, result)
            for run, result in run_baselines(BASELINES, index, track, settings, kin)}


def _demo_at(index, demo, phase):
    return index.at_phase(phase, np.full((len(phase), 1), demo))[1][:, 0]


def test_replay_on_an_unchanged_head_is_the_demonstration(still, index):
    run, result = still["replay"]
    assert run.demo_name == "demo0"
    plan = result.plan
    pos, rot = pose_distance(plan.T_base_ee_target, _demo_at(index, 0, plan.phase))
    assert pos.max() < 1e-9 and rot.max() < 1e-9
    # through the same IK and timing: the achieved tool pose is the demonstration's
    m = result.metrics["metrics"]
    assert m["ik_failures"] == 0 and m["lagging_s"] == 0 and plan.completed
    assert result.samples.error_m.max() < 1e-3
    assert m["duration_adapted_s"] == pytest.approx(index.duration_s[0], abs=0.05)


def test_dmp_reproduces_its_demonstration_on_the_demonstrated_head(still, index):
    run, result = still["dmp"]
    assert run.demo_name == "demo0" and run.settings["frame"] == "head"
    plan = result.plan
    pos, rot = pose_distance(plan.T_base_ee_target, _demo_at(index, 0, plan.phase))
    assert pos.max() < 1e-3 and np.degrees(rot.max()) < 0.5
    assert result.samples.error_m.max() < 1e-3
    assert result.metrics["metrics"]["ik_failures"] == 0 and plan.completed


def test_baseline_names_are_checked_and_the_dmp_says_how_to_install(monkeypatch):
    assert parse_baselines("dmp, replay") == ("replay", "dmp") and parse_baselines(None) == ()
    with pytest.raises(UsageError, match="--baseline 'replay,spline'.*replay, dmp"):
        parse_baselines("replay,spline")
    monkeypatch.setitem(sys.modules, "movement_primitives", None)
    monkeypatch.setitem(sys.modules, "movement_primitives.dmp", None)
    with pytest.raises(UsageError, match=r"pip install 'headadapt\[dmp\]'"):
        parse_baselines("dmp")


def test_fail_on_compares_the_method_with_a_baseline():
    check = chk.parse_check("method.hold_error_mm > dmp.hold_error_mm")
    assert (check.metric, check.other) == ("method.hold_error_mm", "dmp.hold_error_mm")
    values = {"a": {"method.hold_error_mm": 1.0, "dmp.hold_error_mm": 2.0},
              "b": {"method.hold_error_mm": 3.0, "dmp.hold_error_mm": 2.0},
              "c": {"method.hold_error_mm": 3.0}}
    res = chk.evaluate([check], values)
    assert [r.status for r in res] == ["passed", "failed", "skipped"]
    assert "b: method.hold_error_mm = 3, dmp.hold_error_mm = 2" in chk.failure_message(res)
    with pytest.raises(UsageError, match="unknown metric.*spline.hold_error_mm"):
        chk.check_names([chk.parse_check("hold_error_mm < spline.hold_error_mm")],
                        ["hold_error_mm", "dmp.hold_error_mm"])


# --- the sample logs: the method against both baselines on a moving head -------------------------

@pytest.fixture(scope="module")
def sample_runs(tmp_path_factory):
    """book/moving through the command (``adapt --baseline replay,dmp``), bottle/moving through
    the pipeline; demonstrations ingested from the committed samples."""
    from headadapt_cli.ingest.driver import ingest
    from headadapt_cli.ingest.options import load_options
    from headadapt_cli.pipeline import adapt_to_dir, build_index_file

    d = tmp_path_factory.mktemp("sample_runs")
    out = {}
    for task in ("book", "bottle"):
        demos = sorted((SAMPLES / task / "demos").iterdir())
        ingest(demos, d / f"{task}.parquet", load_options(task=task, head_topic=TRACKER))
        build_index_file([d / f"{task}.parquet"], d / f"{task}.index", 0.1, 1)
        track = next((SAMPLES / task / "tracks").glob(f"{task}-track-moving.*"))
        out[task] = d / task / "moving"
        if task == "book":
            r = run_main("adapt", d / "book.index", track, "-o", out[task], "--task", task,
                        "--head-topic", TRACKER, "--truth", track, "--truth-topic", TRUTH,
                        "--baseline", "replay,dmp", "--no-plots", "--allow-unreachable")
            assert r.returncode == 0, r.stderr
            out["book_stdout"] = r.stdout
        else:
            adapt_to_dir(d / "bottle.index", track, out[task], task=task, head_topic=TRACKER,
                         truth_path=track, truth_topic=TRUTH, plots=False,
                         allow_unreachable=True, baselines=BASELINES)
    return out


def _summary(path: Path) -> dict:
    return json.loads((path / "summary.json").read_text())


def test_adapt_writes_each_baseline_as_a_run_of_its_own(sample_runs):
    run = sample_runs["book"]
    lines = sample_runs["book_stdout"].splitlines()
    assert [ln.split()[0] for ln in lines[1:]] == ["method", "replay", "dmp"]
    assert "task metric" in lines[2] and "task-point error" in lines[3]
    stamp = json.loads((run / ".headadapt").read_text())
    for name in BASELINES:
        sub = run / "baselines" / name
        assert {p.name for p in sub.iterdir()} == RUN_FILES
        assert {f"baselines/{name}/{f}" for f in RUN_FILES} <= set(stamp["files"])
        s = _summary(sub)
        assert s["baseline"]["name"] == name and s["task_metrics"]["head"] == "truth"
        assert s["inputs"] == _summary(run)["inputs"]
    assert not list(run.parent.glob(".*tmp-part")) and not list(run.parent.glob(".*.lock"))


def test_the_method_holds_closer_than_both_baselines_on_the_moving_samples(sample_runs):
    """Measured: the mean head-relative task-point error over the hold, on book/moving and
    bottle/moving (the person moves 6 cm and turns 12° during the execution)."""
    for task in ("book", "bottle"):
        run = sample_runs[task]
        mine = _summary(run)["metrics"]["hold_error_mm"]
        theirs = {n: _summary(run / "baselines" / n)["metrics"]["hold_error_mm"]
                  for n in BASELINES}
        assert mine is not None and all(v is not None for v in theirs.values()), theirs
        assert mine < min(theirs.values()), (task, mine, theirs)
        # the replay ignores the head: it is off by the head's offset, centimetres
        assert theirs["replay"] > 10 * mine


# --- the report: baselines beside the method, verdicts on the first screen ----------------------

_PROBE = """<script>
window.addEventListener('load', function () {
  var lines = Array.from(document.querySelectorAll('#verdicts li'));
  var table = document.getElementById('metrics');
  var d = document.createElement('div');
  d.id = 'layout-probe';
  d.textContent = JSON.stringify({height: window.innerHeight,
    lines: lines.map(function (l) { var r = l.getBoundingClientRect();
      return {run: l.dataset.run, top: r.top, bottom: r.bottom}; }),
    table: table.getBoundingClientRect().top});
  document.body.appendChild(d);
});
</script>"""


def test_runs_whose_directory_names_repeat_are_named_by_task_and_track():
    from headadapt_cli.report.run import run_labels

    paths = [Path("out/book/runs/moving"), Path("out/bottle/runs/moving"), Path("x/static")]
    assert run_labels(paths, ["book", "bottle", "book"]) == \
        ["book/moving", "bottle/moving", "book/static"]
    assert run_labels(paths[1:], ["bottle", "book"]) == ["moving", "static"]
    assert run_labels([paths[0], paths[0]], ["book", "book"]) == ["book/moving#1", "book/moving#2"]


def test_report_shows_baselines_beside_the_method_and_verdicts_first(sample_runs, chromium,
                                                                     tmp_path):
    """One run (the report's figures cost about 20 s of CPU per run): its verdict line, its
    baselines' columns and figure, --fail-on naming them, the first screen in Chromium."""
    out = tmp_path / "report"
    r = run_main("report", sample_runs["book"], "-o", out, "--json",
                "--fail-on", "method.hold_error_mm > dmp.hold_error_mm",
                "--fail-on", "replay.task_error_mm < 20")
    assert r.returncode == 0, r.stderr   # the method beats the DMP; the replay is far off
    report = json.loads(r.stdout)
    assert [x["label"] for x in report["runs"]] == ["moving"]
    for x in report["runs"]:
        assert set(x["baselines"]) == set(BASELINES)
        assert x["baselines"]["dmp"]["duration_adapted_s"] > 0
        assert any(f.endswith("/baselines.png") for f in x["figures"])
    assert {c["status"] for c in report["checks"]} == {"passed"}
    page = (out / "index.html").read_text()
    for label in ("moving", "moving · replay", "moving · dmp"):
        assert f'data-metric="hold_error_mm" data-run="{label}"' in page
    # the first screen as a person opening the page sees it: one line per run, above the table
    probe = out / "probe.html"
    probe.write_text(page.replace("</body>", _PROBE + "</body>"))
    try:
        r = run_chromium(chromium, tmp_path, "--window-size=1280,800", "--virtual-time-budget=5000",
                      "--dump-dom", probe.as_uri())
    finally:
        probe.unlink()
    assert r.returncode == 0, r.stderr[-2000:]
    dom = r.stdout
    marker = 'id="layout-probe">'
    layout = json.loads(dom[dom.index(marker) + len(marker):].split("</div>")[0])
    assert [x["run"] for x in layout["lines"]] == ["moving"]
    assert all(0 < x["top"] and x["bottom"] < layout["height"] for x in layout["lines"])
    assert layout["table"] > layout["lines"][-1]["bottom"]
    shot = tmp_path / "first.png"
    r = run_chromium(chromium, tmp_path, "--window-size=1280,800", f"--screenshot={shot}",
                  (out / "index.html").as_uri())
    assert r.returncode == 0 and shot.exists(), r.stderr[-2000:]
    import matplotlib.image as mpimg

    img = (mpimg.imread(shot)[..., :3] * 255).round()
    assert img.shape[:2] == (800, 1280)
    # the verdict tags' colours are in the pixels of the first screen, at the lines' heights
    for colour in ((0xC9, 0xEF, 0xC9), (0xF7, 0xC0, 0xC0)):   # pass, FAIL
        rows = np.flatnonzero((np.abs(img - colour).max(axis=2) < 3).any(axis=1))
        assert rows.size and any(x["top"] - 2 <= rows.min() <= x["bottom"]
                                 for x in layout["lines"]), colour
