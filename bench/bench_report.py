"""Report time: ``headadapt report`` of a 60 s run (target ≤ 10 s).

Builds the run in the bench (10 demonstrations taught on the real URDF, a 60 s head track at
20 Hz that keeps moving, ``adapt`` at 100 Hz output), then times ``write_report`` on it, and on
two runs side by side, and the CPU time of PNG only (``svg=False``, as the demo writes) against
PNG and SVG. Prints where the time goes with ``--profile``.
Run: ``.venv/bin/python bench/bench_report.py``.
"""

from __future__ import annotations

import cProfile
import pstats
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))

from scenario import long_hold_demos, swaying_head_track  # noqa: E402

from headadapt_cli import pipeline  # noqa: E402
from headadapt_cli.headtrack import clean_head_track, write_head_track  # noqa: E402
from headadapt_cli.kinematics import ArmKinematics  # noqa: E402
from headadapt_cli.model import write_demoset  # noqa: E402
from headadapt_cli.report.build import write_report  # noqa: E402


def build_run(d: Path) -> Path:
    """A 60 s adapted run in ``d/run`` (inputs beside it)."""
    kin = ArmKinematics("left")
    write_demoset(d / "demos.parquet", long_hold_demos(kin, 10))
    pipeline.build_index_file([d / "demos.parquet"], d / "demos.index", 0.1, 2)
    t, T = swaying_head_track(60.0, 20.0)
    write_head_track(d / "track.csv", clean_head_track(t, T, "bench"))
    pipeline.adapt_to_dir(d / "demos.index", d / "track.csv", d / "run", task="generic",
                          allow_unreachable=True, plots=False)
    return d / "run"


def main() -> None:
    with tempfile.TemporaryDirectory() as tmp:
        d = Path(tmp)
        t0 = time.perf_counter()
        run = build_run(d)
        build_s = time.perf_counter() - t0
        import pandas as pd

        n = len(pd.read_parquet(run / "trajectory.parquet"))
        times = []
        for k in range(2):
            t0 = time.perf_counter()
            res = write_report([run], d / f"report{k}")
            times.append(time.perf_counter() - t0)
        html_mb = (d / "report0" / "index.html").stat().st_size / 1e6
        m = res.metrics[res.labels[0]]
        print(f"report: 60 s run ({m['duration_adapted_s']:.1f} s adapted, {n} samples, built in "
              f"{build_s:.1f} s): first {times[0]:.2f} s, again {times[1]:.2f} s "
              f"(target <= 10 s); index.html {html_mb:.1f} MB, "
              f"{len(res.figures[res.labels[0]]) // 2} figures as PNG + SVG")
        t0 = time.process_time()
        write_report([run], d / "report_png", jobs=1, svg=False)
        png_cpu = time.process_time() - t0
        t0 = time.process_time()
        write_report([run], d / "report_both", jobs=1)
        both_cpu = time.process_time() - t0
        print(f"report: PNG only (as headadapt demo writes) {png_cpu:.2f} s CPU, PNG and SVG "
              f"{both_cpu:.2f} s CPU (one process)")
        t0 = time.perf_counter()
        write_report([run, run], d / "report_pair")
        pair = time.perf_counter() - t0
        print(f"report: the same run twice side by side: {pair:.2f} s "
              f"({pair / times[1]:.2f}x one run)")
        if "--profile" in sys.argv:
            pr = cProfile.Profile()
            pr.enable()
            write_report([run], d / "report_prof")
            pr.disable()
            pstats.Stats(pr).sort_stats("cumulative").print_stats(30)


if __name__ == "__main__":
    main()
