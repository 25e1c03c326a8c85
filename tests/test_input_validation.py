"""Every value a user gives is checked before work: options, head tracks, demonstration sets,
indexes, extrinsics and config files; each refusal is one line naming the file or option, the
value and what was expected, and leaves nothing behind."""

from __future__ import annotations

import json
import math

import numpy as np
import pandas as pd
import pyarrow as pa
import pyarrow.parquet as pq
import pytest
from entry import run
from hypothesis import given
from hypothesis import strategies as st
from scenario import make_demos, moving_head_track

from headadapt_cli.adapt import AdaptSettings
from headadapt_cli.errors import InputError, SchemaError, UsageError
from headadapt_cli.headtrack import clean_head_track, write_head_track
from headadapt_cli.index import _digest, build_index, read_index, write_index
from headadapt_cli.ingest import load_options
from headadapt_cli.kinematics import ArmKinematics
from headadapt_cli.logs.head import read_extrinsics
from headadapt_cli.model import write_demoset
from headadapt_cli.outputs import dumps_json, write_json
from headadapt_cli.tasks import task_params

HEADER = "time,x,y,z,qx,qy,qz,qw\n"


@pytest.fixture(scope="module")
def files(tmp_path_factory):
    """A demonstration set, its index and a head track near the demonstrations."""
    d = tmp_path_factory.mktemp("valid")
    kin = ArmKinematics("left")
    demos = make_demos(kin, 2)
    write_demoset(d / "demos.parquet", demos)
    write_index(d / "demos.index", build_index(demos))
    t, T = moving_head_track(duration_s=4.0, move=(1.0, 2.0))
    write_head_track(d / "track.csv", clean_head_track(t, T, "track"))
    return d


def one_line_error(err: str) -> str:
    """The error line of stderr; asserts it is the only line and no traceback."""
    lines = [x for x in err.strip().splitlines() if x.startswith("headadapt: error:")]
    assert len(lines) == 1 and "Traceback" not in err, err
    return lines[0]


def assert_nothing_written(tmp_path, name):
    assert not (tmp_path / name).exists()
    assert not [p for p in tmp_path.iterdir() if name in p.name], list(tmp_path.iterdir())


# --- adapt options -----------------------------------------------------------------------------

@pytest.mark.parametrize(("args", "expected"), [
    (("--alpha", "5"), "--alpha 5: must be in (0, 1]"),
    (("--alpha", "-1"), "--alpha -1: must be in (0, 1]"),
    (("--alpha", "0"), "--alpha 0: must be in (0, 1]"),
    (("--alpha", "nan"), "--alpha nan: must be in (0, 1]"),
    (("--rate", "0"), "--rate 0: must be in [1, 10000] Hz"),
    (("--rate", "-5"), "--rate -5: must be in [1, 10000] Hz"),
    (("--rate", "1e-3"), "--rate 0.001: must be in [1, 10000] Hz"),
    (("--control-rate", "0"), "--control-rate 0: must be in [1, 1000] Hz"),
    (("--control-rate", "200"), "--control-rate 200: must be at most the output rate"),
    (("--max-gap", "0"), "--max-gap 0: must be greater than 0"),
    (("--beta", "-1"), "--beta -1: must be at least 0"),
    (("--beta", "nan"), "--beta nan: must be at least 0"),
    (("--beta", "inf"), "--beta inf: must be finite and at least 0"),
    (("--k", "0"), "--k 0: must be at least 1"),
    (("--speed-fraction", "1.5"), "--speed-fraction 1.5: must be in (0, 1]"),
    (("--accel-limit", "0"), "--accel-limit 0: must be greater than 0"),
    (("--tf-slope", "nan"), "--tf-slope nan: must be a finite number"),
    (("--tf-midpoint", "inf"), "--tf-midpoint inf: must be a finite number"),
    (("--task-point-ee", "0", "0", "nan"), "--task-point-ee 0 0 nan: must be three finite"),
])
def test_adapt_option_out_of_range_is_exit_2_before_work(files, tmp_path, capsys, args,
                                                         expected):
    code, _, err = run(capsys, "adapt", files / "demos.index", files / "track.csv",
                       "-o", tmp_path / "out", *args)
    assert code == 2
    assert expected in one_line_error(err)
    assert_nothing_written(tmp_path, "out")


@given(st.floats(allow_nan=False, allow_infinity=False))
def test_alpha_accepted_exactly_in_zero_one(alpha):
    params = task_params("generic")
    if 0.0 < alpha <= 1.0:
        assert AdaptSettings(params=params, alpha=alpha).alpha == alpha
    else:
        with pytest.raises(UsageError, match=r"--alpha .*: must be in \(0, 1\]"):
            AdaptSettings(params=params, alpha=alpha)


@given(st.floats(allow_nan=True, allow_infinity=True))
def test_output_rate_accepted_exactly_in_its_range(rate):
    params = task_params("generic")
    if 20.0 <= rate <= 10_000.0:
        assert AdaptSettings(params=params, output_rate_hz=rate).output_rate_hz == rate
    else:
        with pytest.raises(UsageError, match="--rate"):
            AdaptSettings(params=params, output_rate_hz=rate)


def test_index_options_are_checked_and_nothing_written(files, tmp_path, capsys):
    for args, expected in ((("--beta", "nan"), "--beta nan: must be at least 0"),
                           (("--k", "0"), "--k 0: must be at least 1")):
        code, _, err = run(capsys, "index", files / "demos.parquet", "-o",
                           tmp_path / "x.index", *args)
        assert code == 2 and expected in one_line_error(err)
        assert_nothing_written(tmp_path, "x.index")


# --- summary.json and every --json is valid JSON -----------------------------------------------

def _strict(text: str):
    def refuse(name):
        raise AssertionError(f"{name} in JSON")

    return json.loads(text, parse_constant=refuse)


def test_non_finite_numbers_are_written_as_null(tmp_path):
    obj = {"a": math.nan, "b": [1.0, math.inf, {"c": -math.inf}], "d": np.float64("nan"),
           "e": (np.float32(2.5), 3), "f": "nan"}
    write_json(tmp_path / "s.json", obj)
    back = _strict((tmp_path / "s.json").read_text())
    assert back == {"a": None, "b": [1.0, None, {"c": None}], "d": None, "e": [2.5, 3],
                    "f": "nan"}
    assert _strict(dumps_json(obj)) == back


def test_adapt_summary_and_json_output_are_strict_json(files, tmp_path, capsys):
    code, out, err = run(capsys, "adapt", files / "demos.index", files / "track.csv", "-o",
                         tmp_path / "run", "--no-plots", "--json")
    assert code == 0, err
    _strict(out)
    summary = _strict((tmp_path / "run" / "summary.json").read_text())
    assert summary["settings"]["alpha"] == pytest.approx(0.2)


# --- head tracks -------------------------------------------------------------------------------

def _track_lines(n=40, rate_hz=20.0, scale=1.0, x=0.6):
    return [f"{i / rate_hz * scale:.12g},{x},0.1,0.3,0,0,0,1" for i in range(n)]


@pytest.mark.parametrize(("rows", "expected"), [
    (lambda r: r[:3] + ["0.15,abc,0.1,0.3,0,0,0,1"] + r[4:],
     "row 4, column x: 'abc' is not a number"),
    (lambda r: r[:5] + ["0.25,0.6,0.1,0.3,0,0,zero,1"] + r[6:],
     "row 6, column qz: 'zero' is not a number"),
    (lambda r: r[:2] + ["0.10,1e300,0.1,0.3,0,0,0,1"] + r[3:],
     "row 3: head position (1e+300, 0.1, 0.3) m is 1e+300 m from the base, beyond 100 m"),
    (lambda r: [x.replace(",0.6,", ",10000,") for x in r],
     "row 1: head position (10000, 0.1, 0.3) m is 10000 m from the base"),
    (lambda r: r[:2] + ["0.10,0.6,inf,0.3,0,0,0,1"] + r[3:],
     "row 3, column y: inf is not a finite number"),
    (lambda r: r[:2] + ["0.10,0.6,0.1,0.3,0,-inf,0,1"] + r[3:],
     "row 3, column qy: -inf is not a finite number"),
    (lambda r: _track_lines(scale=1e9),
     "column time looks like nanoseconds (median step 5e+07, largest 1.95e+09); times must be "
     "in seconds: divide them by 1e9"),
    (lambda r: [f"{1.7e18 + i * 5e7:.0f},0.6,0.1,0.3,0,0,0,1" for i in range(40)],
     "column time looks like nanoseconds"),
    (lambda r: _track_lines(scale=1e3),
     "column time looks like milliseconds (median step 50, largest 1950); times must be in "
     "seconds: divide them by 1000"),
    (lambda r: r[:2] + [",0.6,0.1,0.3,0,0,0,1"] + r[3:], "row 3, column time: empty or NaN"),
])
def test_bad_head_track_values_are_exit_1_naming_row_column_value(files, tmp_path, capsys, rows,
                                                                  expected):
    track = tmp_path / "t.csv"
    track.write_text(HEADER + "\n".join(rows(_track_lines())) + "\n")
    code, _, err = run(capsys, "adapt", files / "demos.index", track, "-o", tmp_path / "out")
    line = one_line_error(err)
    assert code == 1 and str(track) in line and expected in line, line
    assert_nothing_written(tmp_path, "out")


def test_empty_cells_and_nan_stay_missing_samples(tmp_path):
    from headadapt_cli.headtrack import read_head_track

    rows = _track_lines(10)
    rows[3] = "0.15,,0.1,0.3,0,0,0,1"
    rows[5] = "0.25,NaN,0.1,0.3,0,0,0,1"
    rows[7] = "0.35,0.6,0.1,0.3,0,0,0,0"
    (tmp_path / "t.csv").write_text(HEADER + "\n".join(rows) + "\n")
    track = read_head_track(tmp_path / "t.csv")
    assert track.counts["missing"] == 3 and track.valid.sum() == 7


def test_parquet_track_with_a_text_cell_is_refused(tmp_path):
    from headadapt_cli.headtrack import read_head_track

    df = pd.DataFrame({"time": [0.0, 0.05, 0.1], "x": ["0.6", "far", "0.6"], "y": 0.1,
                       "z": 0.3, "qx": 0.0, "qy": 0.0, "qz": 0.0, "qw": 1.0})
    df.to_parquet(tmp_path / "t.parquet", index=False)
    with pytest.raises(InputError, match=r"t.parquet: row 2, column x: 'far' is not a number"):
        read_head_track(tmp_path / "t.parquet")


def test_huge_positions_are_refused_by_the_library_too():
    T = np.tile([0.6, 0.1, 0.3, 0, 0, 0, 1.0], (3, 1))
    T[1, 0] = 1e300
    with pytest.raises(InputError, match=r"x.csv: row 2: head position"):
        clean_head_track(np.array([0.0, 0.05, 0.1]), T, "x.csv")


def test_head_far_out_of_reach_stops_the_run_with_exit_3(files, tmp_path, capsys):
    """50 m away (inside the 100 m read limit): the run stops once the target has been out of
    reach for a while; with --allow-unreachable too, as following it would be meaningless."""
    t, T = moving_head_track(duration_s=4.0, shift=(50.0, 0.0, 0.0), move=(0.5, 1.0))
    write_head_track(tmp_path / "far.csv", clean_head_track(t, T, "far"))
    for extra in ((), ("--allow-unreachable",)):
        code, _, err = run(capsys, "adapt", files / "demos.index", tmp_path / "far.csv", "-o",
                           tmp_path / "out", "--no-plots", *extra)
        line = one_line_error(err)
        assert code == 3, err
        assert "far.csv" in line and "left the reachable workspace" in line
        assert "from t=" in line and "more than 1 m out of the arm's reach" in line
        assert_nothing_written(tmp_path, "out")


# --- demonstration sets ------------------------------------------------------------------------

def _rewrite(src, dst, change):
    """Copy the demonstration set ``src`` to ``dst`` with ``change(df) -> df`` applied, keeping
    its schema metadata."""
    table = pq.read_table(src)
    df = change(table.to_pandas())
    out = pa.Table.from_pandas(df, preserve_index=False)
    pq.write_table(out.replace_schema_metadata(table.schema.metadata), dst)
    return dst


def _with(df, row, column, value):
    df = df.copy()
    df.loc[row, column] = value
    return df


@pytest.mark.parametrize(("change", "expected"), [
    (lambda df: pd.concat([df, df.assign(t_s=df.t_s + 100.0)], ignore_index=True),
     "demonstration id 'demo0' is used by two runs of rows"),
    (lambda df: pd.concat([df[df.demo == "demo0"],
                           df[df.demo == "demo0"].assign(t_s=lambda d: d.t_s + 30.0,
                                                         source="other.bag")],
                          ignore_index=True),
     "demonstration id 'demo0': rows disagree on source"),
    (lambda df: _with(df, 7, "left_e1", np.nan),
     "demonstration 'demo0', row 8, column left_e1: nan"),
    (lambda df: _with(df, 4, "head_y", np.nan),
     "demonstration 'demo0', row 5, column head_y: nan"),
    (lambda df: _with(_with(_with(_with(df, 3, "head_qx", 0.0), 3, "head_qy", 0.0), 3,
                            "head_qz", 0.0), 3, "head_qw", 0.0),
     "demonstration 'demo0', row 4, columns head_qx…head_qw: zero quaternion"),
    (lambda df: _with(df, 2, "ee_z", 1e6),
     "demonstration 'demo0', row 3, columns ee_x…ee_z: 1e+06 m from the base"),
    (lambda df: _with(df, 2, "t_s", np.nan), "demonstration 'demo0', row 3, column t_s: nan"),
    (lambda df: df.iloc[:0], "holds no demonstration"),
])
def test_bad_demonstration_set_is_refused_by_index_naming_the_parquet(files, tmp_path, capsys,
                                                                      change, expected):
    bad = _rewrite(files / "demos.parquet", tmp_path / "bad.parquet", change)
    code, _, err = run(capsys, "index", bad, "-o", tmp_path / "x.index")
    line = one_line_error(err)
    assert code == 1 and f"{bad}: " in line and expected in line, line
    assert "demo0.bag" not in line   # the Parquet, not the log it came from
    assert_nothing_written(tmp_path, "x.index")


# --- index files -------------------------------------------------------------------------------

def _tamper(src, dst, change, recompute=True):
    """Copy the index ``src`` to ``dst`` with ``change(meta, arrays)`` applied and (unless
    told otherwise) its checksum recomputed, as a careful forger would."""
    with np.load(src) as z:
        arrays = {k: z[k] for k in z.files if k != "meta"}
        meta = json.loads(str(z["meta"]))
    change(meta, arrays)
    if recompute:
        meta["sha256"] = _digest(arrays, json.loads(json.dumps(meta)))
    with open(dst, "wb") as f:
        np.savez_compressed(f, meta=np.array(json.dumps(meta)), **arrays)
    return dst


def _set(meta_key=None, value=None, array=None, where=None, to=None):
    def change(meta, arrays):
        if meta_key is not None:
            meta[meta_key] = value
        if array is not None:
            a = arrays[array].copy()
            if callable(to):
                a = to(a)
            else:
                a[where] = to
            arrays[array] = a
    return change


@pytest.mark.parametrize(("change", "expected"), [
    (_set(array="T_base_head", where=(1, 5, 3), to=np.nan),
     "T_base_head[1, 5, 3] = nan: must be finite"),
    (_set(array="q_rad", where=(0, 2, 1), to=np.nan), "q_rad[0, 2, 1] = nan: must be finite"),
    (_set(array="gripper_pct", where=(0, 2, 1), to=np.inf),
     "gripper_pct[0, 2, 1] = inf: must be finite or NaN"),
    (_set(array="T_base_ee", to=lambda a: a[:, :-1]), "array T_base_ee is float64"),
    (_set(array="q_rad", to=lambda a: a[..., :7]), "array q_rad is float64"),
    (_set(array="duration_s", where=0, to=0.0), "duration_s[0] = 0: must be finite and positive"),
    (_set(array="T_base_head", where=(0, 0, 0), to=5e3), "T_base_head[0, 0] is 5e+03 m"),
    (_set(array="T_base_ee", where=(0, 0, 6), to=3.0), "T_base_ee[0, 0] has a quaternion of norm"),
    (_set("names", ["demo0"]), "meta tasks has 2 entries for 1 demonstration names"),
    (lambda meta, arrays: meta.update(names=["a"], tasks=["book"], sources=["s"]),
     "array duration_s is float64 (2,), expected float (1,)"),
    (_set("knn_k", 0), "index k = 0: must be at least 1"),
    (_set("knn_k", 3), "index k = 3: must be at most the 2 demonstrations"),
    (_set("beta_m_per_rad", -1.0), "index β = -1: must be at least 0"),
    (_set("beta_m_per_rad", float("nan")), "index β = nan: must be at least 0"),
    (_set("arm", "middle"), "meta arm = 'middle': must be one of left, right"),
    (lambda meta, arrays: meta.pop("tasks"), "index meta lacks tasks"),
])
def test_tampered_index_with_recomputed_checksum_is_refused(files, tmp_path, capsys, change,
                                                            expected):
    bad = _tamper(files / "demos.index", tmp_path / "bad.index", change)
    code, _, err = run(capsys, "adapt", bad, files / "track.csv", "-o", tmp_path / "out")
    line = one_line_error(err)
    assert code == 1 and f"{bad}: " in line and expected in line, line
    assert "rebuild it with `headadapt index`" in line
    assert_nothing_written(tmp_path, "out")


def test_index_meta_is_covered_by_the_checksum(files, tmp_path):
    bad = _tamper(files / "demos.index", tmp_path / "arm.index", _set("arm", "right"),
                  recompute=False)
    with pytest.raises(SchemaError, match="checksum mismatch .*rebuild with `headadapt index`"):
        read_index(bad)
    bad = _tamper(files / "demos.index", tmp_path / "names.index",
                  _set("names", ["demo1", "demo0"]), recompute=False)
    with pytest.raises(SchemaError, match="checksum mismatch"):
        read_index(bad)
    assert read_index(files / "demos.index").names == ("demo0", "demo1")


def test_value_from_the_index_is_named_as_such(files, tmp_path, capsys):
    bad = _tamper(files / "demos.index", tmp_path / "k0.index", _set("knn_k", 0))
    _, _, err = run(capsys, "adapt", bad, files / "track.csv", "-o", tmp_path / "out")
    assert "k0.index: index k = 0: must be at least 1" in one_line_error(err)
    assert "--k" not in err
    _, _, err = run(capsys, "adapt", files / "demos.index", files / "track.csv", "-o",
                    tmp_path / "out", "--k", "3")
    assert "--k 3 exceeds the 2 demonstrations" in one_line_error(err)


# --- extrinsics and config files ---------------------------------------------------------------

@pytest.mark.parametrize(("text", "expected"), [
    ("transforms: 5\n", "must hold a transform (parent, child, translation, rotation or "
                        "matrix) or 'transforms: [...]' a list of them, not int"),
    ("transforms: [5]\n", "transform 1: expected a mapping"),
    ("matrix: [[1, 0.02, 0, 0.1], [0, 1, 0, 0], [0, 0, 1, 1.2], [0, 0, 0, 1]]\n",
     "transform 1: matrix rotation is not orthonormal (|RᵀR − I| up to 0.02, tolerance 1e-06"),
    ("matrix: [[-1, 0, 0, 0], [0, 1, 0, 0], [0, 0, 1, 1.2], [0, 0, 0, 1]]\n",
     "transform 1: matrix rotation is a reflection"),
    ("matrix: [[1, 0, 0, 0], [0, 1, 0, 0], [0, 0, 1, 1.2], [0, 0, 1, 1]]\n",
     "transform 1: matrix last row is [0.0, 0.0, 1.0, 1.0]"),
    ("translation: [0, 0, 1]\nrotation: [0, 0, 0, 0]\n", "transform 1: rotation is a zero"),
    ("translation: [0, 0, 1000]\nrotation: [0, 0, 0, 1]\n", "beyond 100 m"),
    ("translation: [0, 0, .nan]\nrotation: [0, 0, 0, 1]\n", "values must be finite"),
    ("translation: [0, 0, 1]\nrotation: [0, 0, 0, 1\nchild: x\n",
     "extrinsics file does not parse (line 3, column"),
])
def test_bad_extrinsics_are_one_line(tmp_path, text, expected):
    f = tmp_path / "cam.yaml"
    f.write_text(text)
    with pytest.raises(InputError) as err:
        read_extrinsics(f, "base")
    msg = str(err.value)
    assert "\n" not in msg and msg.startswith(f"{f}: ") and expected in msg, msg


def test_orthonormal_matrix_within_tolerance_is_accepted(tmp_path):
    c, s = math.cos(0.3), math.sin(0.3)
    f = tmp_path / "cam.yaml"
    f.write_text(f"matrix: [[{c!r}, {-s!r}, 0, 0.1], [{s!r}, {c!r}, 0, 0], [0, 0, 1, 1.2], "
                 "[0, 0, 0, 1]]\n")
    (e,) = read_extrinsics(f, "base")
    np.testing.assert_allclose(e.T_parent_child[:3], [0.1, 0.0, 1.2])
    np.testing.assert_allclose(e.T_parent_child[5:], [math.sin(0.15), math.cos(0.15)],
                               atol=1e-12)


def test_extrinsics_error_through_ingest_is_exit_1(tmp_path, capsys):
    from test_logs_samples import make_recording, write_recording

    bag = write_recording(tmp_path / "book_01.bag", "ros1-bag", make_recording(duration_s=2.0))
    (tmp_path / "cam.yaml").write_text("transforms: 5\n")
    code, _, err = run(capsys, "ingest", bag, "-o", tmp_path / "d.parquet", "--extrinsics",
                       tmp_path / "cam.yaml")
    assert code == 1 and "cam.yaml: extrinsics file must hold a transform" in one_line_error(err)
    assert_nothing_written(tmp_path, "d.parquet")


@pytest.mark.parametrize(("toml", "expected"), [
    ('[ingest]\nrate_hz = "fast"\n', "[ingest] rate_hz = 'fast': expected a number, not str"),
    ("[ingest]\nalpha = true\n", "[ingest] alpha = True: expected a number, not bool"),
    ("[ingest]\narm = 3\n", "[ingest] arm = 3: expected a string, not int"),
    ("[ingest]\nsalvage = 1\n", "[ingest] salvage = 1: expected true or false, not int"),
    ("ingest = 5\n", "ingest must be a table ([ingest])"),
])
def test_wrong_type_in_the_config_names_file_key_value(tmp_path, toml, expected):
    f = tmp_path / "ingest.toml"
    f.write_text(toml)
    with pytest.raises(UsageError) as err:
        load_options(f)
    assert str(err.value) == f"{f}: {expected}"


def test_ingest_rate_and_alpha_ranges(tmp_path, capsys):
    bag = tmp_path / "book_01.bag"
    bag.write_bytes(b"")
    for args, expected in ((("--rate", "1e-3"), "--rate 0.001: must be in [1, 1000] Hz"),
                           (("--alpha", "nan"), "--alpha nan: must be in (0, 1]"),
                           (("--max-gap", "-1"), "--max-gap -1: must be greater than 0")):
        code, _, err = run(capsys, "ingest", bag, "-o", tmp_path / "d.parquet", *args)
        assert code == 2 and expected in one_line_error(err)
    assert_nothing_written(tmp_path, "d.parquet")


def test_one_id_in_two_demonstration_sets_is_refused(files, tmp_path, capsys):
    code, _, err = run(capsys, "index", files / "demos.parquet", files / "demos.parquet", "-o",
                       tmp_path / "x.index")
    assert code == 1 and "demonstration id 'demo0' is given twice" in one_line_error(err)
    assert_nothing_written(tmp_path, "x.index")


def test_out_of_range_value_from_the_config_names_the_file_and_key(tmp_path):
    f = tmp_path / "ingest.toml"
    f.write_text("[ingest]\nrate_hz = 0.001\n")
    with pytest.raises(UsageError) as err:
        load_options(f)
    assert str(err.value) == f"{f}: [ingest] rate_hz = 0.001: must be in [1, 1000] Hz"
    with pytest.raises(UsageError) as err:   # the command line wins, and is named
        load_options(f, rate_hz=5000.0)
    assert str(err.value) == "--rate 5000: must be in [1, 1000] Hz"
    assert load_options(f, rate_hz=50.0).rate_hz == 50.0


def test_options_are_checked_before_the_inputs_are_read(tmp_path, capsys):
    code, _, err = run(capsys, "adapt", tmp_path / "missing.index", tmp_path / "missing.csv",
                       "-o", tmp_path / "out", "--alpha", "5")
    assert code == 2 and "--alpha 5: must be in (0, 1]" in one_line_error(err)
