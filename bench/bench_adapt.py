"""Adapt throughput: a 60 s head track at 20 Hz, 10 demonstrations, IK and timing included.

Prints the adapted duration per wall-clock second (a multiple of real time; target ≥ 500×)
without the person check and with it (the line ``adapt as run`` is the target's: adapt as users
run it, with the person check, its default), where the time goes, and the person check's share of
adapt's time with it on (target ≤ 20 %). With TRAC-IK (``pytracik``) importable, it also tracks
the adapted run's own targets (one per control step, each seeded with its previous solution) and
compares the cost of a control step with its median solve (target: a step ≤ 2 TRAC-IK tracking
solves). Best of 5 runs each, without and with the check in turn, wall and CPU time, with the
load average (a shared machine's wall time varies with it).
Run: ``.venv/bin/python bench/bench_adapt.py [--profile]``.
"""

from __future__ import annotations

import cProfile
import os
import pstats
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path[:0] = [str(ROOT), str(ROOT / "tests")]  # this checkout's headadapt

from bench_ik import make_tracik  # noqa: E402
from scenario import long_hold_demos, swaying_head_track  # noqa: E402

from headadapt_cli.adapt import AdaptSettings, adapt  # noqa: E402
from headadapt_cli.headtrack import clean_head_track  # noqa: E402
from headadapt_cli.index import build_index  # noqa: E402
from headadapt_cli.kinematics import ArmKinematics  # noqa: E402
from headadapt_cli.person import Person  # noqa: E402
from headadapt_cli.safety import PersonCheck  # noqa: E402
from headadapt_cli.tasks import task_params  # noqa: E402


def main() -> None:
    kin = ArmKinematics("left")
    index = build_index(long_hold_demos(kin, 10))
    t, T = swaying_head_track(60.0, 20.0)
    track = clean_head_track(t, T, "bench")
    settings = AdaptSettings(params=task_params("generic"))
    adapt(index, track, settings, kin)                   # warm-up
    adapt(index, track, settings, kin, person=PersonCheck(kin, settings.params, index, Person()))
    # without and with the person check in turn, so both see the same load
    runs, cpu, shares = [], [], []
    for _ in range(5):
        t0, c0 = time.perf_counter(), time.process_time()
        res = adapt(index, track, settings, kin)
        runs.append(time.perf_counter() - t0)
        cpu.append(time.process_time() - c0)
        person = PersonCheck(kin, settings.params, index, Person())
        t0, c0 = time.perf_counter(), time.process_time()
        checked = adapt(index, track, settings, kin, person=person)
        shares.append((person.elapsed_s, time.perf_counter() - t0, person.cpu_s,
                       time.process_time() - c0))
    wall = min(runs)
    adapted = res.metrics["metrics"]["duration_adapted_s"]
    print(f"adapt: {adapted:.1f} s adapted (demo {res.metrics['metrics']['duration_demo_s']:.1f} s,"
          f" 10 demonstrations, head track 60 s at 20 Hz) in {wall * 1e3:.0f} ms "
          f"-> {adapted / wall:.0f}x real time (target >= 500x); best of 5, CPU "
          f"{min(cpu) * 1e3:.0f} ms -> {adapted / min(cpu):.0f}x; load average "
          f"{os.getloadavg()[0]:.2f}")
    print(f"adapt: {len(res.plan.t_s)} control steps, {wall / len(res.plan.t_s) * 1e6:.0f} us per "
          f"step; task error {res.metrics['metrics']['task_error_mm']:.3f} mm, "
          f"IK failures {res.metrics['metrics']['ik_failures']}")
    checked_wall = min(s[1] for s in shares)
    checked_cpu = min(s[3] for s in shares)
    adapted_checked = checked.metrics["metrics"]["duration_adapted_s"]
    print(f"adapt with the person check: {adapted_checked:.1f} s adapted in "
          f"{checked_wall * 1e3:.0f} ms -> {adapted_checked / checked_wall:.0f}x real time; "
          f"best of 5, CPU {checked_cpu * 1e3:.0f} ms -> {adapted_checked / checked_cpu:.0f}x; "
          f"without it CPU {min(cpu) * 1e3:.0f} ms; load average {os.getloadavg()[0]:.2f}")
    # the figure: adapt as users run it, the person check on (its default)
    print(f"adapt as run (person check on, the default): {adapted_checked / checked_wall:.0f}x "
          f"real time by wall, {adapted_checked / checked_cpu:.0f}x by CPU (target >= 500x); "
          f"without the check {adapted / wall:.0f}x by wall, {adapted / min(cpu):.0f}x by CPU")
    step_us = wall / len(res.plan.t_s) * 1e6
    solve = make_tracik(kin)
    if solve is None:
        print("tracik: pytracik not importable, no baseline")
    else:
        times = np.empty(len(res.plan.t_s))
        q = res.plan.q_arm_rad[0]
        for i, target in enumerate(res.plan.T_base_ee_target):
            t0 = time.perf_counter()
            q, _ = solve(target, q)
            times[i] = time.perf_counter() - t0
        tracik_us = float(np.median(times)) * 1e6
        print(f"adapt per control step: {step_us:.0f} us; TRAC-IK tracking solve: "
              f"{tracik_us:.0f} us; ratio {step_us / tracik_us:.2f}")
    spent, total = min(shares, key=lambda s: s[1])[:2]            # the best run by wall time
    spent_cpu, total_cpu = min(shares, key=lambda s: s[3])[2:]    # by CPU time
    m = checked.metrics["metrics"]
    print(f"adapt: person check {spent * 1e3:.0f} ms of {total * 1e3:.0f} ms "
          f"({len(checked.timed.t_s)} output samples) -> {100 * spent / total:.1f} % of adapt's "
          f"time (target <= 20 %); min distance {m['min_person_distance_m']:.3f} m, "
          f"{m['keep_out_violations']} keep-out violation(s)")
    print(f"adapt: person check CPU time {spent_cpu * 1e3:.0f} ms of {total_cpu * 1e3:.0f} ms "
          f"-> {100 * spent_cpu / total_cpu:.1f} %; load average "
          f"{', '.join(f'{x:.2f}' for x in os.getloadavg())} on {os.cpu_count()} core(s)")
    if "--profile" in sys.argv:
        pr = cProfile.Profile()
        pr.enable()
        adapt(index, track, settings, kin)
        pr.disable()
        pstats.Stats(pr).sort_stats("cumulative").print_stats(25)


if __name__ == "__main__":
    main()
