"""``headadapt report``: runs in, a report directory out (complete or not at all).

REPORT_DIR receives ``index.html`` (self-contained), ``metrics.json`` (schema
``headadapt.report/1``; the object ``--json`` prints) and ``figures/<n>_<run>/<figure>.png|svg``
(``figures/compare.png|svg`` for several runs; PNG only with ``svg=False``, as the demo writes).
``--fail-on`` checks are parsed and their metric names checked before anything is written; a
failing check does not stop the report being written.
"""

from __future__ import annotations

import dataclasses
import logging
import os
import re
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

from headadapt_cli.atomic import REPORT, atomic_dir, claim_output, holds_outputs
from headadapt_cli.errors import UsageError
from headadapt_cli.report.checks import (
    CheckResult,
    check_names,
    evaluate,
    failure_message,
    parse_check,
)
from headadapt_cli.report.metrics import (
    KEEP_OUT_RADIUS_M,
    METRIC_NAMES,
    run_metrics,
    task_metric_specs,
)

if TYPE_CHECKING:
    from headadapt_cli.model import HeadTrack
    from headadapt_cli.report.figures import FigureOptions
    from headadapt_cli.report.run import RunData

REPORT_SCHEMA = "headadapt.report/1"

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class ReportResult:
    """What was written and what the checks found."""

    outdir: Path
    labels: tuple[str, ...]
    paths: tuple[str, ...]
    metrics: dict[str, dict]
    missing: dict[str, tuple[str, ...]]
    figures: dict[str, tuple[str, ...]]
    checks: tuple[CheckResult, ...]
    #: per run label, each baseline's metrics by baseline name
    baselines: dict[str, dict[str, dict]] = dataclasses.field(default_factory=dict)

    @property
    def failure(self) -> str | None:
        """One line naming the failed checks, or ``None``."""
        return failure_message(self.checks)

    def to_json(self) -> dict:
        return {
            "schema": REPORT_SCHEMA,
            "report": str(self.outdir / "index.html"),
            "runs": [{"label": lb, "path": p, "metrics": self.metrics[lb],
                      "missing": list(self.missing[lb]), "figures": list(self.figures[lb]),
                      **({"baselines": self.baselines[lb]} if self.baselines.get(lb) else {})}
                     for lb, p in zip(self.labels, self.paths, strict=True)],
            "checks": [r.to_json() for r in self.checks],
            "passed": self.failure is None,
        }


Rendered = list[tuple[str, bytes, bytes | None]]


@dataclass(frozen=True)
class DrawnRun:
    """One run loaded (with its baselines) and its figures rendered, ready for
    :func:`write_report`: ``(key, PNG, SVG or None)`` per figure, drawn with ``options``."""

    run: RunData
    baselines: tuple[RunData, ...]
    figures: Rendered
    options: FigureOptions


def draw_run(run_dir: str | Path, label: str, options: FigureOptions | None = None,
             head_track: HeadTrack | None = None) -> DrawnRun:
    """Load the run ``run_dir`` under the report's ``label`` for it (:func:`report_labels`) and
    render its figures (what :func:`write_report` does for each run it is not handed drawn);
    ``head_track``: its raw head track as adapt read it (see
    :func:`~headadapt_cli.report.run.load_run`)."""
    from headadapt_cli.report.baselines import load_baselines
    from headadapt_cli.report.figures import FigureOptions
    from headadapt_cli.report.run import load_run

    opt = options or FigureOptions()
    run = load_run(run_dir, label, head_track)
    baselines = load_baselines(run)
    return DrawnRun(run, baselines, _run_figures(run, opt, baselines), opt)


def report_labels(run_dirs: Sequence[str | Path], tasks: Sequence[str]) -> list[str]:
    """The labels the report gives runs ``run_dirs`` of ``tasks`` (the tasks their summaries
    name), to draw a run before the report is written."""
    from headadapt_cli.report.run import run_labels

    return run_labels([Path(p) for p in run_dirs], list(tasks))


def _safe(label: str) -> str:
    return re.sub(r"[^A-Za-z0-9._-]+", "_", label).strip("._") or "run"


@holds_outputs
def write_report(run_dirs: Sequence[str | Path], outdir: str | Path,
                 fail_on: Sequence[str] = (), force: bool = False,
                 keep_out_radius_m: float = KEEP_OUT_RADIUS_M,
                 progress: Callable[[float], None] | None = None,
                 jobs: int | None = None, svg: bool = True,
                 drawn: Sequence[DrawnRun] = ()) -> ReportResult:
    """Report on ``run_dirs`` (``adapt`` output directories) into ``outdir``; the runs'
    figures are drawn by ``jobs`` processes (default: one per core; the same bytes as one),
    as PNG and SVG (PNG only without ``svg``: a third of the drawing time less). ``drawn``:
    runs already loaded and drawn (:func:`draw_run`), used where their directory, label and
    figure options are the ones this report gives them (any other is loaded and drawn here)."""
    from headadapt_cli import __version__
    from headadapt_cli.report.baselines import (
        BASELINES_CAPTION,
        BASELINES_KEY,
        BASELINES_TITLE,
        VERDICT_CSS,
        baseline_name,
        check_values,
        fig_baselines,
        load_baselines,
        verdicts_section,
    )
    from headadapt_cli.report.figures import (
        FIGURES,
        FigureKind,
        FigureOptions,
        fig_compare,
        render,
    )
    from headadapt_cli.report.page import PageFigure, build_page
    from headadapt_cli.report.run import load_run, run_labels

    checks = [parse_check(e) for e in fail_on]
    outdir = Path(outdir)
    run_paths = [Path(p) for p in run_dirs]
    if not run_paths:
        raise UsageError("no run directories given")
    if not keep_out_radius_m > 0:
        raise UsageError(f"--keep-out must be positive, not {keep_out_radius_m:g}")
    if jobs is not None and jobs < 1:
        raise UsageError(f"--jobs {jobs}: must be at least 1")
    claim_output(outdir, kind=REPORT, force=force, inputs=run_paths)
    opt = FigureOptions(keep_out_radius_m=keep_out_radius_m, svg=svg)
    ready = {Path(d.run.path).resolve(): d for d in drawn if d.options == opt}
    runs = [ready[p.resolve()].run if p.resolve() in ready else load_run(p) for p in run_paths]
    labels = run_labels(run_paths, [r.task for r in runs])
    done_runs = [ready.get(p.resolve()) for p in run_paths]
    done_runs = [d if d is not None and d.run.label == lb else None
                 for d, lb in zip(done_runs, labels, strict=True)]
    runs = [d.run if d is not None else dataclasses.replace(r, label=lb)
            for d, r, lb in zip(done_runs, runs, labels, strict=True)]
    if drawn:
        log.info("report: %d of %d run(s) drawn before", sum(d is not None for d in done_runs),
                 len(runs))
    metrics = {r.label: run_metrics(r, keep_out_radius_m) for r in runs}
    baselines = {r.label: d.baselines if d is not None else load_baselines(r)
                 for r, d in zip(runs, done_runs, strict=True)}
    b_metrics = {lb: {baseline_name(b): run_metrics(b, keep_out_radius_m) for b in bs}
                 for lb, bs in baselines.items()}
    specs = {k: v for r in runs for k, v in task_metric_specs(r.summary).items()}
    every = [*metrics.values(), *(m for bm in b_metrics.values() for m in bm.values())]
    names = list(METRIC_NAMES) + [n for m in every for n in m if n not in METRIC_NAMES]
    names = list(dict.fromkeys(names))
    values = check_values(metrics, b_metrics)
    check_names(checks, list(dict.fromkeys(n for v in values.values() for n in v)))
    results = tuple(evaluate(checks, values))
    # the metrics table: each run, then its baselines, one column each
    columns = {r.label: metrics[r.label] for r in runs}
    for r in runs:
        for b in baselines[r.label]:
            columns[b.label] = b_metrics[r.label][baseline_name(b)]
    table_runs = [x for r in runs for x in (r, *baselines[r.label])]
    lead_kind = FigureKind(BASELINES_KEY, BASELINES_TITLE, BASELINES_CAPTION, fig_baselines)

    total = len(runs) * len(FIGURES) + sum(bool(b) for b in baselines.values()) + (len(runs) > 1)
    done = 0
    page_figures: list[PageFigure] = []
    figure_files: dict[str, tuple[str, ...]] = {}
    with atomic_dir(outdir, force=force, kind=REPORT) as tmp:
        (tmp / "figures").mkdir()
        rendered_runs = _rendered(runs, [baselines[r.label] for r in runs], done_runs, opt, jobs)
        for n, (run, rendered) in enumerate(zip(runs, rendered_runs, strict=True), start=1):
            sub = Path("figures") / f"{n}_{_safe(run.label)}"
            (tmp / sub).mkdir()
            files = []
            for key, png, svg_bytes in rendered:
                png_name = (sub / f"{key}.png").as_posix()
                (tmp / png_name).write_bytes(png)
                files.append(png_name)
                svg_name = None
                if svg_bytes is not None:
                    svg_name = (sub / f"{key}.svg").as_posix()
                    (tmp / svg_name).write_bytes(svg_bytes)
                    files.append(svg_name)
                page_figures.append(PageFigure(key, run.label, png, png_name, svg_name))
                done += 1
                if progress is not None:
                    progress(done / total)
            figure_files[run.label] = tuple(files)
        compare = None
        if len(runs) > 1:
            png, svg_bytes = render(fig_compare(runs, opt), svg=opt.svg)
            (tmp / "figures" / "compare.png").write_bytes(png)
            if svg_bytes is not None:
                (tmp / "figures" / "compare.svg").write_bytes(svg_bytes)
            compare = PageFigure("compare", "", png, "figures/compare.png",
                                 "figures/compare.svg" if svg_bytes is not None else None)
            if progress is not None:
                progress(1.0)
        result = ReportResult(
            outdir=outdir, labels=tuple(r.label for r in runs),
            paths=tuple(str(r.path) for r in runs), metrics=metrics,
            missing={r.label: r.missing for r in runs}, figures=figure_files, checks=results,
            baselines=b_metrics)
        from headadapt_cli.outputs import write_json

        write_json(tmp / "metrics.json", result.to_json())
        (tmp / "index.html").write_text(
            build_page(runs, columns, names, results, page_figures, FIGURES, compare,
                       __version__, specs,
                       first=verdicts_section(runs, metrics, baselines, b_metrics),
                       lead=(lead_kind,) if any(baselines.values()) else (),
                       table_runs=table_runs, css=VERDICT_CSS), encoding="utf-8")
    return result


def _run_figures(run, opt, baselines=()) -> Rendered:
    """(key, PNG, SVG or ``None``) of every figure of one run (and the one beside its
    ``baselines``)."""
    from headadapt_cli.report.baselines import BASELINES_KEY, fig_baselines
    from headadapt_cli.report.figures import FIGURES, render

    out = [(kind.key, *render(kind.build(run, opt), svg=opt.svg)) for kind in FIGURES]
    if baselines:
        out.append((BASELINES_KEY, *render(fig_baselines(run, baselines, opt), svg=opt.svg)))
    return out


def _rendered(runs, baselines, done: Sequence[DrawnRun | None], opt,
              jobs: int | None) -> Iterator[Rendered]:
    """The figures of each run, in order: those ``done`` before as they are, the others drawn
    in this process or by a pool of processes (they return bytes; only this process writes the
    report)."""
    todo = [i for i, d in enumerate(done) if d is None]
    jobs = min(jobs or os.cpu_count() or 1, len(todo))
    if jobs <= 1:
        for run, b, d in zip(runs, baselines, done, strict=True):
            yield d.figures if d is not None else _run_figures(run, opt, b)
        return
    from concurrent.futures import ProcessPoolExecutor

    log.info("drawing the figures of %d runs in %d processes", len(todo), jobs)
    with ProcessPoolExecutor(max_workers=jobs) as pool:
        drawn = pool.map(_run_figures, [runs[i] for i in todo], [opt] * len(todo),
                         [baselines[i] for i in todo])
        for d in done:
            yield d.figures if d is not None else next(drawn)
