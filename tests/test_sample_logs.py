"""The committed sample_logs/ are what `make sample-logs` writes, byte for byte."""

import hashlib
from pathlib import Path

import pytest

from headadapt_cli.sim.samples import SAMPLES
from headadapt_cli.sim.simulate import simulate

SAMPLE_DIR = Path(__file__).resolve().parents[1] / "sample_logs"


def digest(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


@pytest.mark.parametrize("task", sorted(SAMPLES))
def test_committed_samples_regenerate_identically(task, tmp_path):
    manifest = simulate(tmp_path / task, SAMPLES[task])
    for f in manifest["files"]:
        committed = SAMPLE_DIR / task / f["path"]
        assert committed.exists(), f"{committed} missing: run make sample-logs"
        assert digest(tmp_path / task / f["path"]) == digest(committed), f["path"]


def test_samples_stay_small():
    total = sum(p.stat().st_size for p in SAMPLE_DIR.rglob("*") if p.is_file())
    assert total <= 20 * 1024 * 1024
