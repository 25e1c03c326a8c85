"""Demonstration sets, indexes and head tracks: written, read back, and refused when wrong."""

import numpy as np
import pytest

from headadapt_cli.errors import InputError, SchemaError, UsageError
from headadapt_cli.headtrack import clean_head_track, read_head_track, write_head_track
from headadapt_cli.index import build_index, read_index, write_index
from headadapt_cli.model import Demonstration, HeadTrack, read_demoset, write_demoset


def demo(name, n=30, arm="left", shift=0.0):
    t = np.arange(n) * 0.05
    pose = np.tile([0.5, 0.2, 0.1, 0, 0, 0, 1.0], (n, 1))
    pose[:, 0] += np.linspace(0, 0.2, n)
    head = np.tile([1.0 + shift, 0.3, 0.3, 0, 0, 1.0, 0], (n, 1))
    q = np.full((n, 14), np.nan)
    q[:, :7] = np.linspace(0, 1, n)[:, None]
    q[:, 7:] = 0.2
    return Demonstration(name=name, task="book", source=f"{name}.bag", arm=arm, t_s=t,
                         T_base_head=head, T_base_ee=pose, q_rad=q,
                         gripper_pct=np.full((n, 2), 100.0))


def test_demoset_round_trip(tmp_path):
    demos = [demo("a"), demo("b", n=40, shift=0.1)]
    write_demoset(tmp_path / "d.parquet", demos, {"rate_hz": 20})
    back = read_demoset(tmp_path / "d.parquet")
    assert [d.name for d in back] == ["a", "b"]
    for d0, d1 in zip(demos, back):
        np.testing.assert_array_equal(d0.T_base_ee, d1.T_base_ee)
        np.testing.assert_array_equal(d0.q_rad, d1.q_rad)
        assert d1.arm == "left" and d1.task == "book" and d1.source == d0.source


def test_demoset_of_other_schema_is_refused(tmp_path):
    import pandas as pd

    pd.DataFrame({"x": [1, 2]}).to_parquet(tmp_path / "other.parquet")
    with pytest.raises(SchemaError, match="schema"):
        read_demoset(tmp_path / "other.parquet")
    (tmp_path / "junk.parquet").write_bytes(b"PAR1 not really")
    with pytest.raises(SchemaError):
        read_demoset(tmp_path / "junk.parquet")


def test_index_aligns_by_phase_and_round_trips(tmp_path):
    idx = build_index([demo("a", n=30), demo("b", n=50)])
    assert idx.T_base_ee.shape == (2, 50, 7)
    # same phase, same relative progress along x, whatever the length
    np.testing.assert_allclose(idx.T_base_ee[0, :, 0], idx.T_base_ee[1, :, 0], atol=1e-9)
    write_index(tmp_path / "x.index", idx)
    back = read_index(tmp_path / "x.index")
    assert back.names == ("a", "b") and back.arm == "left"
    np.testing.assert_array_equal(back.T_base_head, idx.T_base_head)


def test_damaged_or_foreign_index_is_refused(tmp_path):
    write_index(tmp_path / "x.index", build_index([demo("a")]))
    data = (tmp_path / "x.index").read_bytes()
    (tmp_path / "cut.index").write_bytes(data[: len(data) // 2])
    with pytest.raises(SchemaError):
        read_index(tmp_path / "cut.index")
    np.savez(tmp_path / "foreign.npz", meta=np.array('{"schema": "headadapt.index/0"}'))
    with pytest.raises(SchemaError, match="schema"):
        read_index(tmp_path / "foreign.npz")


def test_index_refuses_mixed_arms():
    with pytest.raises(UsageError, match="both arms"):
        build_index([demo("a"), demo("b", arm="right")])


def test_head_track_cleaning_counts_everything(tmp_path):
    t = np.array([0.0, 0.05, 0.05, 0.1, 0.15, 0.2])
    T = np.tile([1.0, 0, 0, 0, 0, 0, 1.0], (6, 1))
    T[1, 3:] = [0, 0, 0, 2.0]       # non-unit: normalised
    T[3, 3:] = 0.0                 # zero quaternion: missing
    T[4, 0] = np.nan               # NaN: missing
    track = clean_head_track(t, T, "x.csv")
    assert track.counts["duplicate_stamps"] == 1
    assert track.counts["missing"] == 2
    assert track.counts["normalised"] == 1
    write_head_track(tmp_path / "t.csv", track)
    back = read_head_track(tmp_path / "t.csv")
    np.testing.assert_allclose(back.t_s, track.t_s)
    assert back.counts["missing"] == 2


def test_bad_head_tracks_are_refused(tmp_path):
    T = np.tile([1.0, 0, 0, 0, 0, 0, 1.0], (3, 1))
    with pytest.raises(InputError, match="backwards"):
        clean_head_track(np.array([0.0, 0.1, 0.05]), T, "x.csv")
    with pytest.raises(InputError, match="no valid sample"):
        clean_head_track(np.array([0.0, 0.1, 0.2]), np.full((3, 7), np.nan), "x.csv")
    (tmp_path / "cols.csv").write_text("t,x\n0,1\n")
    with pytest.raises(InputError, match="lacks column"):
        read_head_track(tmp_path / "cols.csv")
    with pytest.raises(InputError, match="no such"):
        read_head_track(tmp_path / "missing.csv")
    assert isinstance(clean_head_track(np.array([0.0]), T[:1]), HeadTrack)
