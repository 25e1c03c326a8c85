"""Simulated logs through inspect, ingest, index and adapt, as `make demo` runs them."""

import json

import numpy as np
import pytest
from entry import run_main

from headadapt_cli.model import read_demoset


@pytest.fixture(scope="module")
def sim(tmp_path_factory):
    """Two demonstrations and the static track, as bags and MCAPs (the other track kinds are
    the same logs of another head motion: the committed samples read them back)."""
    out = tmp_path_factory.mktemp("sim") / "book"
    r = run_main("simulate", "book", "-o", out, "--demos", "2", "--tracks", "1", "--format", "both",
            "--seed", "5")
    assert r.returncode == 0, r.stderr
    return out


def test_every_simulated_log_reads_back(sim):
    manifest = json.loads((sim / "manifest.json").read_text())
    assert len(manifest["files"]) == 2 * 3                  # (2 demos + 1 track) x 2 formats
    for f in manifest["files"]:
        r = run_main("inspect", sim / f["path"], "--json")
        assert r.returncode == 0, r.stderr
        info = json.loads(r.stdout)
        text = json.dumps(info)
        for topic in f["topics"]:
            assert topic in text
        assert "/robot/joint_states" in text


@pytest.fixture(scope="module")
def ingested(sim, tmp_path_factory):
    """The demonstrations ingested from the bags and from the MCAPs: {suffix: demos.parquet}."""
    d = tmp_path_factory.mktemp("ingested")
    out = {}
    for suffix in ("bag", "mcap"):
        logs = sorted((sim / "demos").glob(f"*.{suffix}"))
        out[suffix] = d / f"{suffix}.parquet"
        r = run_main("ingest", *logs, "-o", out[suffix], "--task", "book", "--head-topic",
                     "/head_tracker/pose")
        assert r.returncode == 0, r.stderr
    return out


def test_bag_and_mcap_give_the_same_demonstrations(ingested):
    sets = {suffix: read_demoset(path) for suffix, path in ingested.items()}
    assert len(sets["bag"]) == len(sets["mcap"]) == 2
    for a, b in zip(sets["bag"], sets["mcap"]):
        np.testing.assert_allclose(a.T_base_ee, b.T_base_ee, atol=1e-9)
        np.testing.assert_allclose(a.T_base_head, b.T_base_head, atol=1e-9)
        np.testing.assert_allclose(a.q_rad, b.q_rad, atol=1e-9)


def test_adapt_to_simulated_tracks_with_ground_truth(sim, ingested, tmp_path):
    assert run_main("index", ingested["bag"], "-o", tmp_path / "d.index").returncode == 0
    track = sim / "tracks" / "book-track-static.bag"
    r = run_main("adapt", tmp_path / "d.index", track, "--head-topic", "/head_tracker/pose",
            "--truth", track, "-o", tmp_path / "run", "--json", "--no-plots")
    assert r.returncode == 0, r.stderr
    s = json.loads(r.stdout)
    tm = s["task_metrics"]
    assert tm["task"] == "book" and tm["head"] == "truth"
    # the book is held at reading distance, facing the eyes, though the head sat elsewhere
    assert abs(tm["eyes_to_book_m"]["mean"] - 0.35) < 0.02
    assert tm["book_gaze_angle_deg"]["mean"] < 5.0
    assert s["metrics"]["hold_time_s"] > 1.0 and s["metrics"]["ik_failures"] == 0
