"""The report page: one self-contained HTML file (figures as base64 PNG, inline CSS, no network).

Runs are laid out side by side: one column per run in the metrics table and in every figure row.
"""

from __future__ import annotations

import base64
import html
import json
from dataclasses import dataclass

from headadapt_cli.report.metrics import MetricSpec, format_value, spec

_CSS = """
body { font-family: system-ui, sans-serif; margin: 1.5em; color: #222; }
h1 { margin-bottom: .2em; } h2 { margin-top: 1.6em; border-bottom: 1px solid #ccc; }
table { border-collapse: collapse; font-size: 14px; }
th, td { border: 1px solid #ccc; padding: 3px 8px; text-align: right; }
th.name, td.name, td.desc { text-align: left; } td.desc { color: #555; font-size: 12px; }
td.fail { background: #fbd0d0; font-weight: bold; } td.pass { background: #d8f3d8; }
.banner { padding: .6em 1em; border-radius: 4px; margin: 1em 0; font-weight: bold; }
.banner.fail { background: #fbd0d0; } .banner.pass { background: #d8f3d8; }
.missing { color: #8a4b00; }
.grid { display: grid; gap: 1em; }
figure { margin: 0; } figure img { width: 100%; height: auto; border: 1px solid #ddd; }
figcaption { font-size: 12px; color: #444; }
pre { font-size: 12px; background: #f6f6f6; padding: .6em; overflow-x: auto; }
"""


@dataclass(frozen=True)
class PageFigure:
    """One rendered figure of one run (or of the comparison, ``run`` = ``""``)."""

    key: str
    run: str
    png: bytes
    png_path: str
    #: ``None``: no SVG written (``headadapt demo``)
    svg_path: str | None


def _e(x: object) -> str:
    return html.escape(str(x), quote=True)


def _img(f: PageFigure, alt: str) -> str:
    data = base64.b64encode(f.png).decode("ascii")
    return (f'<figure data-figure="{_e(f.key)}" data-run="{_e(f.run)}">'
            f'<img alt="{_e(alt)}" src="data:image/png;base64,{data}">'
            f'<figcaption>{_e(f.run or "all runs")} — '
            + (f'<a href="{_e(f.svg_path)}">SVG</a> · ' if f.svg_path is not None else "")
            + f'<a href="{_e(f.png_path)}">PNG</a></figcaption></figure>')


def _grid(cells: list[str], n: int) -> str:
    return (f'<div class="grid" style="grid-template-columns: repeat({n}, minmax(0, 1fr))">'
            + "".join(cells) + "</div>")


def metrics_table(labels: list[str], metrics: dict[str, dict], names: list[str],
                  failed: set[tuple[str, str]], checked: set[str],
                  specs: dict[str, MetricSpec] | None = None) -> str:
    """Rows: metrics; columns: runs. Cells of a checked metric are green/red; a metric the run
    does not have (a figure of another task) shows a dash."""
    head = ("<tr><th class='name'>metric</th>" + "".join(f"<th>{_e(lb)}</th>" for lb in labels)
            + "<th class='name'>meaning</th></tr>")
    rows = []
    for name in names:
        cells = []
        for lb in labels:
            if name not in metrics[lb]:
                cells.append(f'<td data-metric="{_e(name)}" data-run="{_e(lb)}">—</td>')
                continue
            v = metrics[lb][name]
            cls = ("fail" if (lb, name) in failed else "pass") if name in checked else ""
            raw = json.dumps(v)
            cells.append(f'<td class="{cls}" data-metric="{_e(name)}" data-run="{_e(lb)}" '
                         f'data-value="{_e(raw)}">{_e(format_value(name, v, specs))}</td>')
        rows.append(f"<tr><td class='name'><code>{_e(name)}</code></td>{''.join(cells)}"
                    f"<td class='desc'>{_e(spec(name, specs).description)}</td></tr>")
    return f'<table id="metrics">{head}{"".join(rows)}</table>'


def checks_section(results) -> str:
    if not results:
        return "<p>No <code>--fail-on</code> checks were given.</p>"
    failed = [r for r in results if r.failed]
    applied = [r for r in results if r.applies]
    banner = (f'<div class="banner fail" id="checks-status">{len(failed)} of {len(applied)} '
              "check(s) failed</div>" if failed else
              f'<div class="banner pass" id="checks-status">all {len(applied)} check(s) '
              "passed</div>")
    cls = {"failed": "fail", "passed": "pass", "skipped": ""}
    shown = {"failed": "FAIL", "passed": "pass", "skipped": "n/a for this run"}
    rows = "".join(
        f"<tr><td class='name'><code>{_e(r.check.text)}</code></td><td>{_e(r.run)}</td>"
        f"<td>{_e('n/a' if r.value is None else r.value)}</td>"
        f"<td class='{cls[r.status]}'>{shown[r.status]}</td></tr>"
        for r in results)
    return (banner + "<table><tr><th class='name'>--fail-on</th><th>run</th><th>value</th>"
            f"<th>result</th></tr>{rows}</table>")


def runs_section(runs) -> str:
    rows = []
    for r in runs:
        inp = r.summary.inputs
        miss = "".join(f"<li class='missing'>{_e(m)}</li>" for m in r.missing)
        rows.append(
            f"<li><b>{_e(r.label)}</b>: <code>{_e(r.path)}</code> — task {_e(r.task)}, "
            f"{_e(r.arm)} arm, {len(inp.demonstrations)} demonstration(s), "
            f"head track <code>{_e(inp.head_track or 'n/a')}</code>"
            f"{'<ul>' + miss + '</ul>' if miss else ''}</li>")
    return "<ul>" + "".join(rows) + "</ul>"


def settings_section(runs) -> str:
    parts = []
    for r in runs:
        s = r.summary.to_json()
        body = json.dumps({"settings": s["settings"], "inputs": s["inputs"],
                           "version": s["version"]}, indent=2)
        parts.append(f"<details><summary>{_e(r.label)}</summary><pre>{_e(body)}</pre></details>")
    return "".join(parts)


#: figures side by side in a row at most (wider rows make them too small to read)
GRID_COLUMNS = 2


def build_page(runs, metrics: dict[str, dict], metric_names: list[str], results,
               figures: list[PageFigure], kinds, compare: PageFigure | None,
               version: str, specs: dict[str, MetricSpec] | None = None, *, first: str = "",
               lead=(), table_runs=None, css: str = "") -> str:
    """The whole page as a string: ``first`` (HTML, e.g. one verdict line per run) right under
    the title, then the checks, the figures of the ``lead`` kinds, the runs, the metrics table
    (a column per run of ``table_runs``, default ``runs``) and the other figures."""
    labels = [r.label for r in runs]
    n = len(labels)
    cols = min(n, GRID_COLUMNS)
    failed = {(r.run, r.check.metric) for r in results if r.failed}
    checked = {r.check.metric for r in results}
    by_key = {(f.key, f.run): f for f in figures}
    body = [f"<h1>headadapt report</h1><p>{n} run(s): {_e(', '.join(labels))} · "
            f"headadapt {_e(version)}</p>", first,
            "<h2 id='checks'>Checks</h2>", checks_section(results)]
    for kind in lead:
        cells = [_img(by_key[(kind.key, lb)], f"{kind.title}: {lb}") for lb in labels
                 if (kind.key, lb) in by_key]
        body += [f"<h2 id='fig-{_e(kind.key)}'>{_e(kind.title)}</h2>",
                 f"<p>{_e(kind.caption)}</p>", _grid(cells, cols)]
    columns = [r.label for r in (table_runs if table_runs is not None else runs)]
    body += ["<h2 id='runs'>Runs</h2>", runs_section(runs),
             "<h2 id='metrics-title'>Metrics</h2>",
             metrics_table(columns, metrics, metric_names, failed, checked, specs)]
    if compare is not None:
        body += ["<h2>Runs compared</h2>", _img(compare, "runs compared")]
    for kind in kinds:
        cells = [_img(by_key[(kind.key, lb)], f"{kind.title}: {lb}") for lb in labels
                 if (kind.key, lb) in by_key]
        body += [f"<h2 id='fig-{_e(kind.key)}'>{_e(kind.title)}</h2>",
                 f"<p>{_e(kind.caption)}</p>", _grid(cells, cols)]
    body += ["<h2>Settings</h2>", settings_section(runs)]
    return ("<!DOCTYPE html><html lang='en'><head><meta charset='utf-8'>"
            "<meta name='viewport' content='width=device-width, initial-scale=1'>"
            f"<title>headadapt report: {_e(', '.join(labels))}</title>"
            f"<style>{_CSS}{css}</style>"
            "</head><body>" + "\n".join(body) + "</body></html>\n")
