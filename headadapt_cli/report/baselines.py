"""The baselines beside the method in the report, and the page's first screen.

A run directory written with ``adapt --baseline`` holds one run directory per baseline under
``baselines/<name>/`` (:mod:`headadapt_cli.baselines`). Each is loaded as a
:class:`~headadapt_cli.report.run.RunData` sharing the method's inputs (index, head track,
truth, joint limits), measured with the same metrics, shown as a column of its own in the metrics
table (``<run> · <name>``), drawn beside the method (task-point error and the task metric over
time, :func:`fig_baselines`) and named by ``--fail-on`` as ``<name>.<metric>`` (the run itself
as ``method.<metric>``; :func:`check_values`).

The first screen (:func:`verdicts_section`): one line per run, named by task and track, with the
task metric's verdict, its key figure, and the method's hold error against each baseline's.
"""

from __future__ import annotations

import dataclasses
import html
from collections.abc import Mapping

import numpy as np

from headadapt_cli.report.metrics import Value

#: how the run itself is named beside its baselines (``--fail-on 'method.hold_error_mm > …'``)
METHOD = "method"
#: the figure of a run with baselines (figures/<n>_<run>/baselines.png|svg)
BASELINES_KEY = "baselines"
BASELINES_TITLE = "Method against the baselines"
BASELINES_CAPTION = ("Task-point error relative to the head and the task metric through each "
                     "run, for the method and each baseline (replay: the nearest demonstration "
                     "unchanged; dmp: a head-frame Cartesian DMP of it, no phase hold); the "
                     "legend gives each one's hold error, duration, largest joint speed and "
                     "unreachable waypoints.")


def baseline_label(run_label: str, name: str) -> str:
    """The column label of baseline ``name`` of the run labelled ``run_label``."""
    return f"{run_label} · {name}"


def load_baselines(run) -> tuple:
    """The baselines of ``run`` (a RunData) as RunData, in the order adapt knows them; a run
    without baselines gives ``()``."""
    from headadapt_cli.baselines import baseline_summaries
    from headadapt_cli.outputs import BASELINES_DIR
    from headadapt_cli.report.run import _load_kinematics, read_table

    out = []
    for name, summary in baseline_summaries(run.path).items():
        sub = run.path / BASELINES_DIR / name
        table = read_table(sub)
        missing: list[str] = []
        T_base_cam = None
        if run.T_base_cam is not None:   # the wrist camera of the baseline's own joints
            _, T_base_cam = _load_kinematics(summary, run.path, run.arm, table, missing)
        out.append(dataclasses.replace(run, path=sub, label=baseline_label(run.label, name),
                                       summary=summary, table=table, T_base_cam=T_base_cam,
                                       missing=tuple(missing)))
    return tuple(out)


def baseline_name(run) -> str:
    """The baseline's name of a baseline's RunData (``""`` for the method's run)."""
    return str((run.summary.baseline or {}).get("name", ""))


def check_values(metrics: Mapping[str, Mapping[str, Value]],
                 baseline_metrics: Mapping[str, Mapping[str, Mapping[str, Value]]]
                 ) -> dict[str, dict[str, Value]]:
    """Per run label, the values ``--fail-on`` sees: the method's metrics bare and as
    ``method.<metric>``, each baseline's as ``<name>.<metric>``."""
    out = {}
    for label, m in metrics.items():
        values: dict[str, Value] = dict(m)
        values.update({f"{METHOD}.{k}": v for k, v in m.items()})
        for name, bm in baseline_metrics.get(label, {}).items():
            values.update({f"{name}.{k}": v for k, v in bm.items()})
        out[label] = values
    return out


# --- the figure ----------------------------------------------------------------------------------

def _legend(name: str, m: Mapping) -> str:
    def fmt(x, spec: str) -> str:
        return "n/a" if x is None else format(x, spec)

    speed = m.get("max_joint_speed_fraction")
    return (f"{name}: hold error {fmt(m.get('hold_error_mm'), '.1f')} mm, "
            f"{fmt(m.get('duration_adapted_s'), '.1f')} s, joint speed "
            f"{fmt(None if speed is None else speed * 100, '.0f')} %, "
            f"{m.get('ik_failures', 0)} unreachable")


def fig_baselines(run, baselines, opt=None):
    """The method and its baselines through the run: task-point error [mm] (log scale) and the
    task's first figure (its target band shaded), one line each, labelled with its figures."""
    from headadapt_cli.report.figures import new_figure
    from headadapt_cli.report.task import task_series

    fig = new_figure(8, 5.4)
    ax1, ax2 = fig.subplots(2, 1, sharex=True)
    variants = [(METHOD, run)] + [(baseline_name(b) or b.label, b) for b in baselines]
    band_drawn = False
    for (name, r), color in zip(variants, ("C0", "C3", "C2", "C4", "C5")):
        tb = r.table
        t = tb["t_s"].to_numpy()
        err = np.maximum(tb["error_mm"].to_numpy(), 1e-2)
        ax1.plot(t, err, lw=1.6 if name == METHOD else 1.2, color=color,
                 label=_legend(name, r.metrics))
        series = task_series(r)
        if series:
            s = series[0]
            ax2.plot(s.t_s, s.values, lw=1.6 if name == METHOD else 1.2, color=color,
                     label=name)
            if s.target is not None and not band_drawn:
                lo, hi = s.target
                ax2.axhspan(lo, hi, color="0.85", zorder=0, label="target")
                band_drawn = True
            ax2.set_ylabel(f"{s.short} [{s.unit}]", fontsize=12)
            ax2.set_title(s.label, fontsize=13)
    ax1.set_yscale("log")
    ax1.set_ylabel("task-point error [mm]", fontsize=12)
    ax1.set_title("Head-relative error at the task point", fontsize=13)
    ax2.set_xlabel("time [s]", fontsize=12)
    for ax in (ax1, ax2):
        ax.grid(alpha=0.3)
        ax.tick_params(labelsize=11)
        ax.legend(loc="best", fontsize=9)
    fig.suptitle(f"{run.label}: method against the baselines", fontsize=15)
    return fig


# --- the first screen ----------------------------------------------------------------------------

def _e(x: object) -> str:
    return html.escape(str(x), quote=True)


def key_figure(summary) -> str:
    """The task metric's key figure of a run, as text: its first figure over the hold (the
    largest value of a one-sided target, the range of a two-sided one) against the target."""
    tm = summary.task_metrics or {}
    figures = [(k, v) for k, v in tm.items() if isinstance(v, dict) and "max" in v]
    if not figures:
        return tm.get("reason", "no task metric") if tm else "no task metric"
    key, f = figures[0]
    unit, target = f.get("unit", ""), str(f.get("target", ""))
    shown = (f"max {f['max']:.3g} {unit}" if target.startswith("<=")
             else f"{f['min']:.3g}–{f['max']:.3g} {unit}")
    name = key[:-len(unit) - 1] if unit and key.endswith(f"_{unit}") else key
    return f"{name.replace('_', ' ')} {shown} (target {target} {unit})"


def _verdict(summary) -> tuple[str, str]:
    tm = summary.task_metrics
    if not tm:
        return "none", "no task metric"
    return ("pass", "PASS") if tm.get("pass") else ("fail", "FAIL")


def _mm(x) -> str:
    return "n/a" if x is None else f"{x:.1f} mm"


def verdict_line(run, metrics: Mapping[str, Value], baselines,
                 baseline_metrics: Mapping[str, Mapping[str, Value]]) -> str:
    """One run's line: label, task verdict, key figure, the method's hold error against each
    baseline's (with the baseline's own task verdict)."""
    cls, word = _verdict(run.summary)
    mine = metrics.get("hold_error_mm")
    errors = [f"{METHOD} {_e(_mm(mine))}"]
    for b in baselines:
        name = baseline_name(b)
        theirs = baseline_metrics.get(name, {}).get("hold_error_mm")
        b_cls, b_word = _verdict(b.summary)
        worse = (isinstance(mine, int | float) and isinstance(theirs, int | float)
                 and mine > theirs)
        errors.append(f"<span class='vs{' worse' if worse else ''}'>{_e(name)} "
                      f"{_e(_mm(theirs))} <span class='tag {b_cls}'>{b_word}</span></span>")
    return (f"<li class='verdict' data-run='{_e(run.label)}' data-verdict='{cls}'>"
            f"<b class='run'>{_e(run.label)}</b> <span class='tag {cls}'>{word}</span> "
            f"<span class='key'>{_e(key_figure(run.summary))}</span> · hold error "
            + ", ".join(errors) + "</li>")


def verdicts_section(runs, metrics, baselines, baseline_metrics) -> str:
    """The first screen's lines, one per run (see :func:`verdict_line`)."""
    lines = [verdict_line(r, metrics[r.label], baselines.get(r.label, ()),
                          baseline_metrics.get(r.label, {})) for r in runs]
    return "<ul id='verdicts'>" + "".join(lines) + "</ul>"


VERDICT_CSS = """
#verdicts { list-style: none; padding: 0; margin: .6em 0 1em; font-size: 16px; }
#verdicts li { padding: .35em .6em; border-bottom: 1px solid #e4e4e4; }
#verdicts .run { display: inline-block; min-width: 8.5em; }
.tag { padding: 1px 6px; border-radius: 3px; font-weight: bold; font-size: 14px; }
.tag.pass { background: #c9efc9; } .tag.fail { background: #f7c0c0; }
.tag.none { background: #eee; }
#verdicts .vs { color: #555; } #verdicts .vs.worse { color: #a33; }
"""
