"""The person check: body volumes, robot geometry from the URDF, keep-out, contact zone, the
near-face speed cap, refusal (exit 5), --allow-contact, --no-person-check, --person TOML, and
the simulated lean and turn-away tracks."""

import json

import numpy as np
import pandas as pd
import pytest
from entry import run

from headadapt_cli.errors import EXIT_PERSON
from headadapt_cli.kinematics import ArmKinematics
from headadapt_cli.person import PARTS, Person, body_pose, load_person
from headadapt_cli.plan import FLAG_KEEP_OUT
from headadapt_cli.safety import PersonCheck, segment_distance
from headadapt_cli.tasks import task_params

SPEED_CAP = Person().limits.near_face_speed_mps


@pytest.fixture(scope="module")
def kin():
    return ArmKinematics("left")


@pytest.fixture(scope="module")
def bottle(tmp_path_factory, kin):
    """The committed bottle demonstrations ingested and indexed, and the simulated person's
    lean and turn-away head tracks as CSV files."""
    from pathlib import Path

    from headadapt_cli.index import read_index
    from headadapt_cli.ingest.driver import ingest
    from headadapt_cli.ingest.options import load_options
    from headadapt_cli.pipeline import build_index_file
    from headadapt_cli.sim.session import track_session

    d = tmp_path_factory.mktemp("bottle")
    demos = sorted((Path(__file__).parents[1] / "sample_logs" / "bottle" / "demos").glob("*.mcap"))
    ingest(demos, d / "demos.parquet",
           load_options(task="bottle", head_topic="/head_tracker/pose"), force=True)
    build_index_file([d / "demos.parquet"], d / "bottle.index", 0.1, 1)
    tracks = {}
    for kind in ("lean", "turn-away"):
        s = track_session(kin, "bottle", kind, seed=2, duration_s=9.0)
        path = d / f"{kind}.csv"
        pd.DataFrame(np.column_stack([s.head_t_s, s.T_base_head]),
                     columns=["time", "x", "y", "z", "qx", "qy", "qz", "qw"]).to_csv(path,
                                                                                     index=False)
        tracks[kind] = path
    return {"dir": d, "index": d / "bottle.index",
            "demo_index": read_index(d / "bottle.index"), **tracks}


def test_arm_geometry_follows_the_urdf(kin):
    """The collision parts sit where pinocchio's own geometry placements put them, and the tool
    frame where the kinematics puts it; every bound is below the exact distance."""
    import coal
    import pinocchio as pin

    from headadapt_cli.collision import ArmGeometry, _load

    geom = ArmGeometry(kin)
    Q = kin.random_q(np.random.default_rng(1), 4)
    R, p = geom.placements(Q)
    M_tool = geom.tool_placement(Q)
    assert np.allclose(M_tool[:, :3, 3], kin.fk_batch(Q)[:, :3], atol=1e-9)
    model, parts = _load(str(kin.urdf_path.resolve()), kin.urdf_path.stat().st_mtime_ns,
                         tuple(kin.joint_names), kin.tool_frame)
    data = model.createData()
    for i, q in enumerate(Q):
        q_model = np.zeros(model.nq)
        q_model[[model.idx_qs[model.getJointId(n)] for n in kin.joint_names]] = q
        pin.forwardKinematics(model, data, q_model)
        for g, part in enumerate(parts):
            M = data.oMi[part.joint].homogeneous @ part.M_joint_part
            assert np.allclose(M[:3, 3], p[i, g], atol=1e-9)
    assert len(parts) >= 15      # Baxter's arm: shoulder to finger tips
    # bounds are lower bounds of the exact (coal) distance to the head
    check = PersonCheck(kin, task_params("generic"), None, Person())
    heads = np.tile([0.75, 0.35, 0.3, 0, 0, 0, 1.0], (len(Q), 1))
    bound = check.bounds(Q, heads, np.inf).d
    exact, _ = check.distances(Q, heads, np.inf)
    assert np.all(bound <= exact.d + 1e-9)
    assert isinstance(check._shapes[0], coal.Ellipsoid)


def test_segment_distance_against_sampling():
    rng = np.random.default_rng(0)
    a0, a1, b0, b1 = (rng.normal(size=(40, 3)) for _ in range(4))
    d = segment_distance(a0, a1, b0, b1)
    u = np.linspace(0, 1, 101)
    pa = a0[:, None] + u[None, :, None] * (a1 - a0)[:, None]
    pb = b0[:, None] + u[None, :, None] * (b1 - b0)[:, None]
    brute = np.linalg.norm(pa[:, :, None] - pb[:, None], axis=-1).min(axis=(1, 2))
    assert np.all(d <= brute + 1e-9) and np.all(brute - d < 0.05)


def test_body_hangs_upright_below_the_head():
    T = np.array([[1.0, 0.5, 0.4, 0, np.sin(0.3), 0, np.cos(0.3)]])   # head pitched 34°
    body = body_pose(Person().body, T)
    torso_top, torso_bottom = body.capsule_a_m[0, 2], body.capsule_b_m[0, 2]
    assert np.allclose(torso_top[:2], torso_bottom[:2])          # upright whatever the pitch
    assert torso_bottom[2] < torso_top[2] < 0.4
    assert PARTS == ("head", "neck", "shoulders", "torso")


def test_person_toml(tmp_path):
    good = tmp_path / "child.toml"
    good.write_text("[body]\nhead_semi_axes_m = [0.09, 0.07, 0.11]\ntorso_radius_m = 0.12\n"
                    "[limits]\nkeep_out_margin_m = 0.08\nnear_face_speed_mps = 0.1\n")
    person = load_person(good)
    assert person.body.head_semi_axes_m == (0.09, 0.07, 0.11)
    assert person.limits.keep_out_margin_m == pytest.approx(0.08)
    assert person.source == str(good)


def test_bad_person_file_is_a_usage_error(tmp_path, capsys, bottle):
    bad = tmp_path / "bad.toml"
    bad.write_text("[limits]\nkeep_out_margin = 0.1\n")
    out = tmp_path / "run"
    code, _, err = run(capsys, "adapt", bottle["index"], bottle["turn-away"], "-o", out,
                       "--person", bad)
    assert code == 2
    assert "bad.toml" in err and "keep_out_margin" in err and "keep_out_margin_m" in err
    assert not out.exists()


@pytest.fixture(scope="module")
def lean_runs(tmp_path_factory, bottle, seed4):
    """adapt on the lean track without the check, and seed 4's lean track allowed."""
    from headadapt_cli.cli import main

    d = tmp_path_factory.mktemp("lean")
    runs = {}
    seed4_lean = seed4 / "sim" / "tracks" / "bottle-track-lean.mcap"
    for name, index, track, extra in (
            ("unchecked", bottle["index"], bottle["lean"], ["--no-person-check"]),
            ("allowed", seed4 / "bottle.index", seed4_lean,
             ["--allow-contact", "--head-topic", "/head_tracker/pose"])):
        out = d / name
        try:
            main(["-q", "adapt", str(index), str(track), "-o", str(out), "--no-plots", *extra])
        except SystemExit as exit_:
            runs[name] = (exit_.code, out)
    return runs


def test_lean_would_cross_the_face_without_the_check(lean_runs, bottle, kin):
    """The transfer alone (no person check) comes at the face on the lean track: the check,
    run afterwards on its output samples (the cone of the demonstrations selected at each),
    finds violations at the head."""
    from headadapt_cli.adapt import AdaptSettings, adapt
    from headadapt_cli.headtrack import clean_head_track

    code, out = lean_runs["unchecked"]
    assert code == 0
    summary = json.loads((out / "summary.json").read_text())
    assert summary["person"] == {"checked": False}
    table = pd.read_csv(bottle["lean"])
    track = clean_head_track(table["time"].to_numpy(),
                             table[["x", "y", "z", "qx", "qy", "qz", "qw"]].to_numpy(), "lean")
    settings = AdaptSettings(params=task_params("bottle"))
    res = adapt(bottle["demo_index"], track, settings, kin)
    check = PersonCheck(kin, settings.params, bottle["demo_index"], Person())
    k = res.timed.knot
    report = check.check(res.timed.t_s, res.timed.q_rad, res.samples.T_base_head,
                         selected=res.plan.selected[k], weights=res.plan.weights[k],
                         T_head_ee_demo=res.samples.T_head_ee_demo)
    assert (report.keep_out | report.too_fast).any()
    assert report.first is not None and report.first.part == "head"


def test_lean_is_held(bottle, capsys, tmp_path):
    """With the check, adapt holds the phase while the head is in the way and slows near the
    face: this lean track then keeps the margin and the cap (seed 4's is refused, below)."""
    out = tmp_path / "checked"
    code, _, err = run(capsys, "-q", "adapt", bottle["index"], bottle["lean"], "-o", out,
                       "--no-plots")
    assert code == 0, err
    m = json.loads((out / "summary.json").read_text())["metrics"]
    assert m["keep_out_violations"] == 0 and m["near_face_speed_violations"] == 0
    assert m["phase_hold_s"] > 0
    assert m["min_person_distance_m"] >= Person().limits.keep_out_margin_m


def test_allow_contact_writes_and_flags(lean_runs):
    code, out = lean_runs["allowed"]
    assert code == 0
    summary = json.loads((out / "summary.json").read_text())
    m = summary["metrics"]
    table = pd.read_parquet(out / "trajectory.parquet")
    assert {f"person_{p}_m" for p in PARTS} <= set(table.columns)
    flagged = (table["flags"].to_numpy() & FLAG_KEEP_OUT) != 0
    # every output sample under the margin is flagged (and so is a control step the loop
    # found inside; the samples on the way from it may already be clear)
    margin = summary["person"]["limits"]["keep_out_margin_m"]
    inside = table[[f"person_{p}_m" for p in PARTS]].to_numpy().min(axis=1) < margin
    assert inside.sum() == m["keep_out_violations"] > 0
    assert flagged[inside].all()
    assert "keep-out margin 5 cm" in summary["person"]["first_violation"]
    assert m["min_person_distance_m"] == pytest.approx(
        table[[f"person_{p}_m" for p in PARTS]].to_numpy().min(), abs=1e-6)
    assert m["phase_hold_s"] > 0         # it held first


def test_turn_away_passes_and_keeps_the_cap_near_the_face(bottle, tmp_path, capsys):
    out = tmp_path / "turn"
    code, stdout, err = run(capsys, "adapt", bottle["index"], bottle["turn-away"], "-o", out,
                            "--no-plots")
    assert code == 0, err
    assert "0 keep-out and 0 speed violation(s)" in stdout
    summary = json.loads((out / "summary.json").read_text())
    m = summary["metrics"]
    assert m["keep_out_violations"] == 0 and m["near_face_speed_violations"] == 0
    assert 0 < m["near_face_max_speed_mps"] <= SPEED_CAP + 1e-3
    assert summary["person"]["contact_zone"] == "lips"
    assert summary["person"]["contact_s"] > 0           # the bottle reached the lips
    table = pd.read_parquet(out / "trajectory.parquet")
    near = table["near_face"].to_numpy()
    assert near.any() and table["tool_speed_mps"].to_numpy()[near].max() <= SPEED_CAP + 1e-3
    # the report takes the person metrics for --fail-on
    from headadapt_cli.report.checks import evaluate, parse_check
    from headadapt_cli.report.metrics import run_metrics
    from headadapt_cli.report.run import load_run

    metrics = {"turn": run_metrics(load_run(out))}
    results = evaluate([parse_check("keep_out_violations>0"),
                        parse_check("near_face_max_speed_mps>0.15"),
                        parse_check("min_person_distance_m>0")], metrics)
    assert [r.failed for r in results] == [False, False, True]


@pytest.fixture(scope="module")
def seed4(tmp_path_factory):
    """Simulated bottle demonstrations (seed 4: two approaches to the lips some degrees apart)
    ingested and indexed, with its moving and lean head tracks."""
    from headadapt_cli.ingest.driver import ingest
    from headadapt_cli.ingest.options import load_options
    from headadapt_cli.pipeline import build_index_file
    from headadapt_cli.sim.simulate import SimulateOptions, simulate

    d = tmp_path_factory.mktemp("seed4")
    simulate(d / "sim", SimulateOptions(task="bottle", demos=2, tracks=("moving", "lean"),
                                        formats=("mcap",), seed=4))
    ingest(sorted((d / "sim" / "demos").glob("*.mcap")), d / "demos.parquet",
           load_options(task="bottle", head_topic="/head_tracker/pose"), force=True)
    build_index_file([d / "demos.parquet"], d / "bottle.index", 0.1, 1)
    return d


def test_the_contact_cone_follows_the_selected_demonstration(seed4, capsys, kin):
    """Each demonstration has its own approach direction; a normal approach passes the cone
    around the selected one at its phase (it left the cone around the mean of all: refused),
    and the head leaning into the bottle is still refused: exit 5 naming the first violation,
    nothing written."""
    from headadapt_cli.index import read_index

    zone = PersonCheck(kin, task_params("bottle"), read_index(seed4 / "bottle.index"),
                       Person()).zone
    assert zone is not None and zone.approach_demo_head.shape == (2, 3)
    apart = np.degrees(np.arccos(zone.approach_demo_head[0] @ zone.approach_demo_head[1]))
    assert apart > 1.0
    # without a selection, the mean; a selection of one, that demonstration's direction
    assert np.allclose(zone.approach_at(None, None)[0], zone.approach_head)
    one = zone.approach_at(np.array([[1]]), np.array([[1.0]]))[0]
    assert np.allclose(one, zone.approach_demo_head[1])
    tracks = seed4 / "sim" / "tracks"
    out = seed4 / "moving"
    code, stdout, err = run(capsys, "adapt", seed4 / "bottle.index",
                            tracks / "bottle-track-moving.mcap", "-o", out, "--no-plots",
                            "--head-topic", "/head_tracker/pose")
    assert code == 0, err
    assert "0 keep-out and 0 speed violation(s)" in stdout
    assert json.loads((out / "summary.json").read_text())["person"]["contact_s"] > 0
    out = seed4 / "lean"
    code, _, err = run(capsys, "-q", "adapt", seed4 / "bottle.index",
                       tracks / "bottle-track-lean.mcap", "-o", out, "--no-plots",
                       "--head-topic", "/head_tracker/pose")
    assert code == EXIT_PERSON
    line = [ln for ln in err.splitlines() if "violation" in ln][0]
    assert "bottle-track-lean.mcap" in line and "keep-out violation" in line and "t=" in line
    assert "cm from the head" in line and "--allow-contact" in line
    assert not out.exists()
