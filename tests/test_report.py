"""headadapt report: figures with real content, metrics, --fail-on, the CLI, and the page in
headless Chromium — on runs adapted in this module from demonstrations taught on the real URDF."""

from __future__ import annotations

import io
import json
import operator
import shutil
import xml.etree.ElementTree as ET

import numpy as np
import pytest
from browser import run_chromium
from entry import run_main
from hypothesis import given
from hypothesis import strategies as st
from scenario import make_demos, moving_head_track

from headadapt_cli import pipeline
from headadapt_cli.adapt import AdaptOverrides
from headadapt_cli.atomic import STAMP_NAME
from headadapt_cli.errors import UsageError
from headadapt_cli.headtrack import clean_head_track, write_head_track
from headadapt_cli.kinematics import ArmKinematics
from headadapt_cli.model import write_demoset
from headadapt_cli.report import checks as chk
from headadapt_cli.report import figures as figs
from headadapt_cli.report.metrics import (
    METRIC_NAMES,
    run_metrics,
    task_metric_specs,
    task_metrics_from_summary,
)
from headadapt_cli.report.plots import knot_rows
from headadapt_cli.report.run import load_run
from headadapt_cli.report.task import column_series, geometric_series, task_hold, task_series
from headadapt_cli.summary import RunSummary

DROPOUT = slice(40, 50)          # head-track rows made NaN (10 missing samples)


@pytest.fixture(scope="module")
def kin():
    return ArmKinematics("left")


@pytest.fixture(scope="module")
def runs(tmp_path_factory, kin):
    """Two adapt output directories: ``follow`` (video preset, k = 2, a head track with a
    dropout, every waypoint reached) and ``book`` (book preset, k = 1, the head darts out of
    reach for half a second: some waypoints unreachable, written with --allow-unreachable)."""
    d = tmp_path_factory.mktemp("report_runs")
    write_demoset(d / "demos.parquet", make_demos(kin, 3))
    pipeline.build_index_file([d / "demos.parquet"], d / "demos.index", 0.1, 2)
    t, T = moving_head_track()
    T_drop = T.copy()
    T_drop[DROPOUT] = np.nan
    write_head_track(d / "track.csv", clean_head_track(t, T_drop, "track"))
    T_far = T.copy()
    T_far[(t >= 2.5) & (t < 3.0), :3] += [0.5, 0.3, 0.2]
    write_head_track(d / "darting.csv", clean_head_track(t, T_far, "darting"))
    pipeline.adapt_to_dir(d / "demos.index", d / "track.csv", d / "follow", task="video",
                          plots=False)
    pipeline.adapt_to_dir(d / "demos.index", d / "darting.csv", d / "book", task="book",
                          overrides=AdaptOverrides(knn_k=1), allow_unreachable=True, plots=False)
    book = json.loads((d / "book" / "summary.json").read_text())["metrics"]
    assert book["ik_failures"] > 0, "the scenario needs a run with unreachable waypoints"
    return d


@pytest.fixture(scope="module")
def follow(runs):
    return load_run(runs / "follow")


@pytest.fixture(scope="module")
def book(runs):
    return load_run(runs / "book")


def run_cli(*args):
    """The command through the real entry point in this process (no process behaviour is
    tested here; a start-up costs seconds of imports per run)."""
    return run_main(*args)


@pytest.fixture(scope="module")
def cli_report(runs):
    """``headadapt report follow book -o report --fail-on ... --json --jobs 2`` (ik_failures
    fails): the figures drawn in two processes, one per run."""
    out = runs / "report"
    r = run_cli("report", runs / "follow", runs / "book", "-o", out,
                *[a for c in CLI_CHECKS for a in ("--fail-on", c[0])], "--json", "--jobs", "2")
    return r, out


#: (expression, metric, operator, threshold) of the CLI report's checks
CLI_CHECKS = (("final_error_mm>2", "final_error_mm", ">", 2),
              ("ik_failures>0", "ik_failures", ">", 0),
              ("max_joint_speed_fraction>=0.95", "max_joint_speed_fraction", ">=", 0.95),
              ("task_face_offset_pct_width_max > 5", "task_face_offset_pct_width_max", ">", 5))


# --- loading ----------------------------------------------------------------------------------

def test_run_loads_its_inputs(follow, kin):
    assert follow.missing == ()
    assert follow.demo_names == ("demo0", "demo1", "demo2")
    assert follow.demo_T_base_ee.shape[0] == 3 and follow.demo_T_base_ee.shape[2] == 7
    np.testing.assert_array_equal(follow.limits.lower_rad, kin.lower_rad)
    ht = follow.head_track
    assert np.isnan(ht.T_base_head).any(axis=1).sum() == DROPOUT.stop - DROPOUT.start
    assert len(ht.t_filtered_s) == len(ht.t_s) - (DROPOUT.stop - DROPOUT.start)
    assert follow.arm_joints == kin.joint_names
    assert follow.T_base_cam.shape == (len(follow.table), 7)       # video: the wrist camera
    assert follow.truth_track is None


def test_missing_inputs_are_named_and_the_report_still_works(runs, tmp_path):
    run = tmp_path / "moved"
    shutil.copytree(runs / "follow", run)
    summary = json.loads((run / "summary.json").read_text())
    summary["inputs"].update(index=str(tmp_path / "gone.index"),
                             head_track=str(tmp_path / "gone.csv"))
    (run / "summary.json").write_text(json.dumps(summary))
    data = load_run(run)
    assert data.demo_T_base_ee is None and data.head_track is None
    assert any("gone.index" in m for m in data.missing)
    assert any("gone.csv" in m for m in data.missing)
    for kind in figs.FIGURES:                          # every figure still draws
        fig = kind.build(data, figs.FigureOptions())
        assert all(ax.has_data() for ax in fig.axes if ax.name != "3d")
        if kind.key in ("paths", "head_track"):      # the two that lost an input
            assert _has_content(fig)


# --- figures: real content --------------------------------------------------------------------

def _has_content(fig) -> bool:
    png, _ = figs.render(fig)
    import matplotlib.image as mpimg

    img = mpimg.imread(io.BytesIO(png), format="png")
    return img.shape[0] > 100 and float(img[..., :3].std()) > 0.05


def _lines(ax, label):
    return [ln for ln in ax.get_lines() if ln.get_label() == label]


def test_paths_figure(follow):
    fig = figs.fig_paths(follow, figs.FigureOptions(keep_out_radius_m=0.12))
    ax3, top, side, front = fig.axes
    assert ax3.name == "3d"
    n = len(follow.table)
    for ax in (top, side, front):
        assert len(_lines(ax, "demonstrations (3)")) == 1
        demo_lines = [ln for ln in ax.get_lines() if ln.get_color() == "0.55"
                      and ln.get_linestyle() == "-"]
        assert len(demo_lines) == 3
        assert len(_lines(ax, "achieved (FK)")[0].get_xdata()) == n
        assert len(_lines(ax, "adapted target")[0].get_xdata()) == n
        assert len(_lines(ax, "demonstrated heads")[0].get_xdata()) == 3
        head_axes = [c for c in ax.collections if len(c.get_segments()) == 12]
        assert len(head_axes) == 3                       # x, y, z of 12 head poses
        (circle,) = ax.patches
        assert circle.get_radius() == pytest.approx(0.12)
    x, y = _lines(top, "achieved (FK)")[0].get_data()
    np.testing.assert_allclose(x, follow.table["ee_x"])
    np.testing.assert_allclose(y, follow.table["ee_y"])
    assert _has_content(fig)


def test_head_track_figure(follow):
    fig = figs.fig_head_track(follow, figs.FigureOptions())
    axes = [a for a in fig.axes]
    assert len(axes) == 6
    ht = follow.head_track
    for ax in axes:
        assert len(_lines(ax, "raw")[0].get_xdata()) == len(ht.t_s)
        assert len(_lines(ax, "filtered (EMA)")[0].get_xdata()) == len(ht.t_filtered_s)
        assert len(_lines(ax, "missing (10)")[0].get_xdata()) == 10
        assert ax.get_ylabel().endswith("[m]") or ax.get_ylabel().endswith("[deg]")
    # the filter lags the raw track while the head moves
    raw_x = _lines(axes[0], "raw")[0].get_ydata()
    filt_x = _lines(axes[0], "filtered (EMA)")[0].get_ydata()
    assert np.nanmax(np.abs(np.interp(ht.t_filtered_s, ht.t_s, raw_x) - filt_x)) > 1e-3
    assert _has_content(fig)


def test_error_and_tf_figure(follow):
    fig = figs.fig_error_tf(follow, figs.FigureOptions())
    err_ax, tf_ax = fig.axes[0], fig.axes[1]          # then their twins (degrees, d)
    np.testing.assert_allclose(_lines(err_ax, "task-point error [mm]")[0].get_ydata(),
                               follow.table["error_mm"])
    np.testing.assert_allclose(_lines(tf_ax, "TF")[0].get_ydata(), follow.table["tf"])
    assert "[mm]" in err_ax.get_ylabel() and "TF" in tf_ax.get_ylabel()


def test_selection_figure_shows_weights_for_k2(follow, book):
    fig = figs.fig_selection(follow, figs.FigureOptions())
    assert len(fig.axes) == 2
    sel, weights = fig.axes
    switches = follow.metrics["selection_switches"]
    if switches:
        assert len(_lines(sel, f"switch ({switches})")[0].get_xdata()) == switches
    assert len(weights.collections) == 3                 # one stacked band per demonstration
    assert [t.get_text() for t in sel.get_yticklabels()] == ["demo0", "demo1", "demo2"]
    assert len(figs.fig_selection(book, figs.FigureOptions()).axes) == 1   # k = 1: no weights


def test_phase_figure_shades_holds(book):
    fig = figs.fig_phase(book, figs.FigureOptions())
    (ax,) = fig.axes
    labels = [c.get_label() for c in ax.collections]
    assert book.metrics["phase_hold_s"] > 0 and "phase held / slowed" in labels
    phase = _lines(ax, "phase (adapted)")[0].get_ydata()
    np.testing.assert_allclose(phase, book.table["phase"])
    assert _has_content(fig)


def test_joints_figure_has_every_joint_and_its_limits(follow, kin):
    fig = figs.fig_joints(follow, figs.FigureOptions())
    assert len(fig.axes) == 14
    for r, name in enumerate(kin.joint_names):
        pos, vel = fig.axes[2 * r], fig.axes[2 * r + 1]
        assert pos.get_ylabel() == f"{name} [rad]" and vel.get_ylabel() == f"{name} [rad/s]"
        limits = sorted(ln.get_ydata()[0] for ln in pos.get_lines()
                        if ln.get_linestyle() == "--")
        np.testing.assert_allclose(limits, [kin.lower_rad[r], kin.upper_rad[r]])
        vlim = max(ln.get_ydata()[0] for ln in vel.get_lines() if ln.get_linestyle() == "--")
        assert vlim == pytest.approx(kin.velocity_limit_rad_s[r])
        assert len(_lines(pos, "demonstrated")[0].get_xdata()) == len(follow.table)
    assert _has_content(fig)


def test_demonstrated_posture_matches_the_index(follow):
    q = figs.demo_posture(follow)
    i = len(follow.table) // 3
    row = follow.table.iloc[i]
    n = follow.demo_names.index(row["demo_0"])
    m = follow.demo_names.index(row["demo_1"])
    qa = [np.interp(row["phase"], follow.demo_phase, follow.demo_q_arm_rad[n, :, j])
          for j in range(7)]
    qb = [np.interp(row["phase"], follow.demo_phase, follow.demo_q_arm_rad[m, :, j])
          for j in range(7)]
    np.testing.assert_allclose(q[i], row["weight_0"] * np.array(qa)
                               + row["weight_1"] * np.array(qb))


def test_ik_figure_marks_every_unreachable_waypoint(book):
    fig = figs.fig_ik(book, figs.FigureOptions())
    pos_ax, rot_ax = fig.axes
    n = book.metrics["ik_failures"]
    for ax in (pos_ax, rot_ax):
        (marks,) = _lines(ax, f"unreachable ({n})")
        assert len(marks.get_xdata()) == n
        assert ax.get_yscale() == "log"
    tol = [ln for ln in pos_ax.get_lines() if ln.get_label().startswith("tolerance")]
    assert tol[0].get_ydata()[0] == pytest.approx(1.0)          # 1 mm
    worst = max(_lines(pos_ax, f"unreachable ({n})")[0].get_ydata())
    assert worst == pytest.approx(book.summary.ik["max_pos_err_mm"], rel=1e-3)


def test_geometric_task_figures_agree_with_the_run(book):
    tb, p = book.table, book.params
    dist, angle = geometric_series(tb, p.task_point_ee, p.task_point_head)
    assert dist.unit == "cm" and angle.unit == "deg"
    # TF's distance d is taken between the task points in the demonstration; where the arm
    # follows the head exactly (TF = 1, error < 0.1 mm and 0.05°) the achieved distance between
    # them is the demo's d, which the table holds per control step (interpolated here)
    rows = knot_rows(tb)
    # (on the control clock: the timing may stretch the output clock, e.g. near the face)
    t_ctrl = (tb["t_track_s"] - tb["t_track_s"].iloc[0]).to_numpy()
    d_demo = np.interp(t_ctrl, tb["t_plan_s"].to_numpy()[rows], tb["d_m"].to_numpy()[rows])
    ok = ((tb["tf"] > 0.999) & (tb["error_mm"] < 0.1) & (tb["error_deg"] < 0.05)).to_numpy()
    assert ok.sum() > 100
    np.testing.assert_allclose(dist.values[ok] / 100, d_demo[ok], atol=1e-3)
    assert np.all((angle.values >= 0) & (angle.values <= 180))


@pytest.mark.parametrize("name", ["follow", "book"])
def test_task_series_agree_with_the_summary(name, follow, book):
    run = {"follow": follow, "book": book}[name]
    tm = run.summary.task_metrics
    assert tm["task"] == run.task and tm["head"] == "used"
    hold = task_hold(run.table)
    assert hold.any() and run.metrics["hold_time_s"] == pytest.approx(
        np.sum(np.diff(run.table["t_s"], prepend=0.0)[hold]), abs=1e-6)
    keyed = {s.key: s for s in task_series(run) if s.key}
    figures = {k for k, v in tm.items() if isinstance(v, dict)}
    assert figures and figures <= set(keyed)
    for key in figures:
        v = keyed[key].values[hold]
        for stat, fn in (("mean", np.mean), ("max", np.max), ("min", np.min),
                         ("p95", lambda x: np.percentile(x, 95))):
            assert fn(v) == pytest.approx(tm[key][stat], abs=2e-4), (key, stat)
        lo, hi = keyed[key].target
        within = np.mean((v >= lo - 1e-9) & (v <= hi + 1e-9))
        assert within == pytest.approx(tm[key]["within_target"], abs=1e-4), key


def test_task_figure_of_a_video_run_shows_the_camera_image(follow):
    fig = figs.fig_task(follow, figs.FigureOptions())
    image = fig.axes[0]
    assert image.get_xlabel() == "u [px]" and image.get_ylim()[0] > image.get_ylim()[1]
    (path,) = _lines(image, "face centre (whole run)")
    assert len(path.get_xdata()) == len(follow.table)
    series_axes = [ax for ax in fig.axes if ax.get_xlabel() == "time [s]"
                   or ax.get_ylabel().startswith("offset")]
    assert len(series_axes) == 2
    assert _has_content(fig)


def test_task_columns_are_plotted_when_the_run_has_them(follow):
    tb = follow.table.assign(task_face_offset_px=np.linspace(0, 10, len(follow.table)),
                             task_face_offset_pct=np.linspace(0, 2, len(follow.table)))
    s = column_series(tb)
    assert [(x.label, x.unit) for x in s] == [("face offset", "px"), ("face offset", "%")]
    np.testing.assert_allclose(s[0].values, tb["task_face_offset_px"])


def test_compare_figure(follow, book):
    fig = figs.fig_compare([follow, book], figs.FigureOptions())
    err = fig.axes[0]
    assert [ln.get_label() for ln in err.get_lines()] == ["follow", "book"]
    assert _has_content(fig)


# --- metrics and checks -------------------------------------------------------------------------

def test_metrics_carry_the_summary_and_derived_figures(follow):
    m = run_metrics(follow)
    assert list(m)[:len(METRIC_NAMES)] == list(METRIC_NAMES)
    for k, v in follow.metrics.items():
        assert m[k] == v
    assert m["duration_ratio"] == pytest.approx(m["duration_adapted_s"] / m["duration_demo_s"])
    assert m["head_missing_samples"] == 10
    assert 0 < m["min_joint_limit_margin_rad"] < 3
    d_min = m["min_ee_head_distance_m"]
    assert run_metrics(follow, keep_out_radius_m=d_min * 0.99)["keep_out_s"] == 0.0
    assert run_metrics(follow, keep_out_radius_m=2.0)["keep_out_s"] == pytest.approx(
        follow.table["t_s"].iloc[-1])
    assert 0 < run_metrics(follow, keep_out_radius_m=d_min * 1.2)["keep_out_s"]
    tm = follow.summary.task_metrics
    assert m["task_pass"] == tm["pass"]
    assert m["task_face_offset_pct_width_max"] == tm["face_offset_pct_width"]["max"]
    assert m["task_face_offset_px_pass"] == tm["face_offset_px"]["pass"]


def test_task_metrics_are_flattened_with_units(book):
    got = task_metrics_from_summary(book.summary)
    tm = book.summary.task_metrics
    for fig in ("eyes_to_book_m", "book_gaze_angle_deg"):
        for stat in ("mean", "p95", "max", "min", "within_target", "pass"):
            assert got[f"task_{fig}_{stat}"] == tm[fig][stat]
    specs = task_metric_specs(book.summary)
    assert specs["task_eyes_to_book_m_max"].unit == "m"
    assert "0.35" in specs["task_eyes_to_book_m_max"].description
    assert specs["task_book_gaze_angle_deg_mean"].unit == "deg"
    assert task_metrics_from_summary(RunSummary(metrics={}, task_metrics=None)) == {}
    # a run whose task was never reached: only the verdict
    assert task_metrics_from_summary(RunSummary(metrics={}, task_metrics={
        "task": "book", "pass": False, "reason": "never reached"})) == {"task_pass": False}


OPS = {">": operator.gt, ">=": operator.ge, "<": operator.lt, "<=": operator.le,
       "==": operator.eq, "!=": operator.ne}


@given(st.sampled_from(sorted(OPS)), st.floats(-1e6, 1e6), st.floats(-1e6, 1e6),
       st.booleans())
def test_check_fails_exactly_when_the_expression_holds(op, value, threshold, spaced):
    text = f"final_error_mm {op} {threshold!r}" if spaced else f"final_error_mm{op}{threshold!r}"
    check = chk.parse_check(text)
    (res,) = chk.evaluate([check], {"run": {"final_error_mm": value}})
    assert res.failed == OPS[op](value, threshold)


def test_checks_on_booleans_and_missing_values():
    c = chk.parse_check("completed==false")
    assert c.threshold is False
    res = chk.evaluate([c], {"a": {"completed": True}, "b": {"completed": False},
                             "c": {"completed": None}, "d": {}})
    assert [r.failed for r in res] == [False, True, True, False]     # n/a fails
    assert [r.status for r in res] == ["passed", "failed", "failed", "skipped"]
    msg = chk.failure_message(res)
    assert "\n" not in msg and "b: completed = false" in msg and "c: completed = n/a" in msg


@pytest.mark.parametrize("bad", ["final_error_mm", "final_error_mm=>2", "final_error_mm>",
                                 "final_error_mm>abc", ">2", "final_error_mm>nan",
                                 "final error>2"])
def test_malformed_checks_are_usage_errors(bad):
    with pytest.raises(UsageError, match="--fail-on"):
        chk.parse_check(bad)


def test_unknown_metric_lists_the_names():
    with pytest.raises(UsageError) as err:
        chk.check_names([chk.parse_check("final_eror_mm>2")], METRIC_NAMES)
    assert "final_eror_mm" in str(err.value) and "task_error_mm" in str(err.value)


# --- the command ------------------------------------------------------------------------------

def test_cli_report_writes_everything_and_fails_the_check(cli_report, runs):
    r, out = cli_report
    assert r.returncode == chk.EXIT_CHECK_FAILED, r.stderr
    summaries = {n: json.loads((runs / n / "summary.json").read_text()) for n in ("follow", "book")}
    book = summaries["book"]["metrics"]
    # what must fail, from summary.json and Python's operators
    values = {n: {**s["metrics"], "task_face_offset_pct_width_max":
                  (s.get("task_metrics") or {}).get("face_offset_pct_width", {}).get("max")}
              for n, s in summaries.items()}
    expected = set()
    for _, metric, op, thr in CLI_CHECKS:
        for n in ("follow", "book"):
            v = values[n][metric]
            if summaries[n]["settings"]["task"] != "video" and metric.startswith("task_"):
                continue                                   # skipped: not this run's task
            if v is None or OPS[op](v, thr):
                expected.add((n, metric))
    assert ("book", "ik_failures") in expected and ("follow", "ik_failures") not in expected
    err = r.stderr.strip().splitlines()
    assert len(err) == 1 and "Traceback" not in r.stderr
    assert f"book: ik_failures = {book['ik_failures']}" in err[0]
    assert f"{len(expected)} check(s) failed" in err[0]
    for n, metric in expected:
        assert f"{n}: {metric} = " in err[0]
    report = json.loads(r.stdout)
    assert report == json.loads((out / "metrics.json").read_text())
    assert report["passed"] is False
    assert [x["label"] for x in report["runs"]] == ["follow", "book"]
    assert report["runs"][1]["metrics"]["ik_failures"] == book["ik_failures"]
    failed = {(c["run"], c["metric"]) for c in report["checks"] if c["failed"]}
    assert failed == expected
    skipped = {(c["run"], c["metric"]) for c in report["checks"] if c["status"] == "skipped"}
    assert skipped == {("book", "task_face_offset_pct_width_max")}
    assert len(report["checks"]) == 2 * len(CLI_CHECKS)
    for run in report["runs"]:
        assert len(run["figures"]) == 2 * len(figs.FIGURES)
        for f in run["figures"]:
            data = (out / f).read_bytes()
            if f.endswith(".png"):
                assert data[:8] == b"\x89PNG\r\n\x1a\n"
            else:
                assert ET.fromstring(data).tag.endswith("svg")
    assert (out / "figures" / "compare.svg").exists()
    page = (out / "index.html").read_text()
    assert page.count("<img ") == 2 * len(figs.FIGURES) + 1
    assert "http://" not in page.replace("http://www.w3.org", "") and "https://" not in page
    assert not list(runs.glob(".report*"))                  # no temporary left behind


PASSING = ("--fail-on", "ik_failures>0", "--fail-on", "completed==false",
           "--fail-on", "task_error_mm>=2")


@pytest.fixture(scope="module")
def serial_report(runs, tmp_path_factory):
    """The report of follow and book drawn in one process (``--jobs 1``), written with --force
    into a directory once the user's file in it is gone; before that, the attempts refused while
    it was there. {"refused", "foreign", "stale_kept", "written": results, "out": the report}"""
    out = tmp_path_factory.mktemp("serial") / "ok"
    out.mkdir()
    (out / "stale.txt").write_text("old")
    got: dict = {"out": out}
    got["refused"] = run_cli("report", runs / "follow", "-o", out, *PASSING)
    # --force does not delete a file headadapt did not write ...
    got["foreign"] = run_cli("report", runs / "follow", "-o", out, "--force")
    got["stale_kept"] = (out / "stale.txt").exists()
    (out / "stale.txt").unlink()
    got["written"] = run_cli("report", runs / "follow", runs / "book", "-o", out, "--force",
                             "--jobs", "1")
    return got


def test_cli_passing_checks_exit_0_and_force_replaces(serial_report, runs, tmp_path):
    r = serial_report["refused"]
    assert r.returncode == 2 and "exists" in r.stderr
    r = serial_report["foreign"]
    assert r.returncode == 2 and "stale.txt" in r.stderr and serial_report["stale_kept"]
    r = serial_report["written"]                            # the directory, emptied: written
    assert r.returncode == 0, r.stderr
    # ... and replaces a report it wrote (a new directory in its place, nothing left beside)
    out = tmp_path / "ok"
    shutil.copytree(serial_report["out"], out)
    old = (out / "metrics.json").stat().st_ino
    r = run_cli("report", runs / "follow", "-o", out, "--force", *PASSING)
    assert r.returncode == 0, r.stderr
    assert "wrote" in r.stdout and (out / "index.html").exists()
    report = json.loads((out / "metrics.json").read_text())
    assert report["passed"] is True and [x["label"] for x in report["runs"]] == ["follow"]
    stamp = json.loads((out / STAMP_NAME).read_text())
    assert (out / "metrics.json").stat().st_ino != old and stamp["command"] == "report"
    assert "metrics.json" in stamp["files"]
    assert sorted(p.name for p in tmp_path.iterdir()) == ["ok"]   # no temporary, lock, old copy


def test_cli_usage_and_input_errors_write_nothing(runs, tmp_path):
    out = tmp_path / "never"
    r = run_cli("report", runs / "follow", "-o", out, "--fail-on", "final_eror_mm>2")
    assert r.returncode == 2 and "final_eror_mm" in r.stderr and "ik_failures" in r.stderr
    r = run_cli("report", runs / "follow", "-o", out, "--fail-on", "final_error_mm~2")
    assert r.returncode == 2 and "METRIC OP VALUE" in r.stderr
    (tmp_path / "not_a_run").mkdir()
    r = run_cli("report", tmp_path / "not_a_run", "-o", out)
    assert r.returncode == 1 and "summary.json" in r.stderr
    broken = tmp_path / "broken"
    shutil.copytree(runs / "follow", broken)
    (broken / "trajectory.parquet").write_bytes(b"not parquet")
    r = run_cli("report", broken, "-o", out)
    assert r.returncode == 1 and "trajectory.parquet" in r.stderr and "Traceback" not in r.stderr
    r = run_cli("report", runs / "follow", "-o", runs / "follow", "--force")
    assert r.returncode == 2 and (runs / "follow" / "summary.json").exists()
    assert not out.exists() and not list(tmp_path.glob(".never*"))


def test_help_documents_metrics_and_exit_codes():
    r = run_cli("report", "--help")
    assert r.returncode == 0
    for name in METRIC_NAMES:
        assert name in r.stdout
    assert "4 a --fail-on" in " ".join(r.stdout.split())


# --- the page in a browser --------------------------------------------------------------------

_PROBE = """<script>
window.addEventListener('load', function () {
  var imgs = Array.from(document.images);
  var ok = imgs.filter(function (i) { return i.complete && i.naturalWidth > 0; }).length;
  var d = document.createElement('div');
  d.id = 'render-probe';
  d.textContent = 'decoded=' + ok + '/' + imgs.length;
  document.body.appendChild(d);
});
</script>"""


def test_page_renders_in_headless_chromium(chromium, cli_report, tmp_path):
    _, out = cli_report
    page = (out / "index.html").read_text()
    probe = out / "probe.html"          # beside the page: same relative links
    probe.write_text(page.replace("</body>", _PROBE + "</body>"))
    try:
        r = run_chromium(chromium, tmp_path, "--virtual-time-budget=10000", "--dump-dom",
                      probe.as_uri())
    finally:
        probe.unlink()
    assert r.returncode == 0, r.stderr[-2000:]
    dom = r.stdout
    n_img = 2 * len(figs.FIGURES) + 1
    assert f"decoded={n_img}/{n_img}" in dom
    report = json.loads((out / "metrics.json").read_text())
    for run in report["runs"]:
        for name in ("final_error_mm", "ik_failures", "duration_adapted_s"):
            assert f'data-metric="{name}" data-run="{run["label"]}"' in dom
    book = report["runs"][1]["metrics"]
    assert f">{book['ik_failures']}</td>" in dom
    assert "check(s) failed" in dom
    shot = tmp_path / "shot.png"
    r = run_chromium(chromium, tmp_path, "--window-size=1400,2000", f"--screenshot={shot}",
                  (out / "index.html").as_uri())
    assert r.returncode == 0 and shot.exists(), r.stderr[-2000:]
    import matplotlib.image as mpimg

    img = mpimg.imread(shot)
    assert img.shape[:2] == (2000, 1400) and float(img[..., :3].std()) > 0.05


def test_figures_drawn_in_processes_equal_those_drawn_in_one(runs, cli_report, serial_report):
    """--jobs 2 draws each run's figures in a pool (the CLI report), --jobs 1 in the command's
    own process: the same files, the same PNG pixels."""
    from headadapt_cli.report.build import write_report

    assert serial_report["written"].returncode == 0, serial_report["written"].stderr
    one, (_, two) = serial_report["out"], cli_report
    runs_one = json.loads((one / "metrics.json").read_text())["runs"]
    runs_two = json.loads((two / "metrics.json").read_text())["runs"]
    assert [r["label"] for r in runs_one] == ["follow", "book"]
    assert [r["figures"] for r in runs_one] == [r["figures"] for r in runs_two]
    assert [r["metrics"] for r in runs_one] == [r["metrics"] for r in runs_two]
    pngs = [name for r in runs_one for name in r["figures"] if name.endswith(".png")]
    assert len(pngs) == 2 * len(figs.FIGURES)
    for name in pngs:
        assert (one / name).read_bytes() == (two / name).read_bytes(), name
    with pytest.raises(UsageError, match="--jobs 0"):
        write_report([runs / "follow"], runs / "none", jobs=0)
