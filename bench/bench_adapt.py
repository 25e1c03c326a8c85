"""Adapt throughput: a 60 s head track at 20 Hz, 10 demonstrations, IK and timing included.

Prints the adapted duration per wall-clock second (a multiple of real time; target ≥ 500×) and
where the time goes. Run: ``.venv/bin/python bench/bench_adapt.py``.
"""

from __future__ import annotations

import cProfile
import pstats
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))

from scenario import Q_TASK0, T_HEAD_EE_TASK, offset_head  # noqa: E402

from headadapt_cli.adapt import AdaptSettings, adapt  # noqa: E402
from headadapt_cli.headtrack import clean_head_track  # noqa: E402
from headadapt_cli.index import build_index  # noqa: E402
from headadapt_cli.kinematics import ArmKinematics  # noqa: E402
from headadapt_cli.sim.teach import TeachingProfile, teach_demonstration  # noqa: E402
from headadapt_cli.tasks import task_params  # noqa: E402


def main() -> None:
    kin = ArmKinematics("left")
    rng = np.random.default_rng(0)
    profile = TeachingProfile(approach_s=2.5, hold_s=55.0, retreat_s=2.5)
    demos = []
    for i in range(10):
        dx, dy, dz = rng.uniform(-0.04, 0.04, 3)
        demos.append(teach_demonstration(kin, offset_head(dx, dy, dz, rng.uniform(-8, 8)),
                                         T_HEAD_EE_TASK, name=f"d{i}", task="video",
                                         profile=profile, q_seed=Q_TASK0))
    index = build_index(demos)
    t = np.arange(0.0, 60.0, 0.05)                       # 20 Hz
    T = np.array([offset_head(0.03 * np.sin(0.2 * x), 0.03 * np.sin(0.13 * x), 0.01,
                              6.0 * np.sin(0.1 * x)) for x in t])
    track = clean_head_track(t, T, "bench")
    settings = AdaptSettings(params=task_params("generic"))
    adapt(index, track, settings, kin)                   # warm-up
    runs = []
    for _ in range(3):
        t0 = time.perf_counter()
        res = adapt(index, track, settings, kin)
        runs.append(time.perf_counter() - t0)
    wall = min(runs)
    adapted = res.metrics["metrics"]["duration_adapted_s"]
    print(f"adapt: {adapted:.1f} s adapted (demo {res.metrics['metrics']['duration_demo_s']:.1f} s,"
          f" 10 demonstrations, head track 60 s at 20 Hz) in {wall * 1e3:.0f} ms "
          f"-> {adapted / wall:.0f}x real time (target >= 500x)")
    print(f"adapt: {len(res.plan.t_s)} control steps, {wall / len(res.plan.t_s) * 1e6:.0f} us per "
          f"step; task error {res.metrics['metrics']['task_error_mm']:.3f} mm, "
          f"IK failures {res.metrics['metrics']['ik_failures']}")
    if "--profile" in sys.argv:
        pr = cProfile.Profile()
        pr.enable()
        adapt(index, track, settings, kin)
        pr.disable()
        pstats.Stats(pr).sort_stats("cumulative").print_stats(25)


if __name__ == "__main__":
    main()
