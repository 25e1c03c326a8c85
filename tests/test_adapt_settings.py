"""adapt's settings: defaults defined once in AdaptSettings/TaskParams, user choices as a typed
AdaptOverrides from the command line to the library."""

import json

import pytest
from entry import run_main
from scenario import make_demos, moving_head_track

from headadapt_cli.adapt import AdaptOverrides, AdaptSettings
from headadapt_cli.errors import UsageError
from headadapt_cli.headtrack import clean_head_track, write_head_track
from headadapt_cli.kinematics import ArmKinematics
from headadapt_cli.model import write_demoset
from headadapt_cli.pipeline import build_index_file
from headadapt_cli.tasks import task_params


def test_no_overrides_keep_the_preset_and_the_library_defaults():
    preset = task_params("book")
    settings = AdaptOverrides().settings(AdaptOverrides().task_params(preset))
    assert settings == AdaptSettings(params=preset)
    assert (settings.alpha, settings.max_gap_s) == (AdaptSettings.alpha, AdaptSettings.max_gap_s)
    assert settings.output_rate_hz == AdaptSettings.output_rate_hz


def test_overrides_apply_where_given_and_index_values_fill_the_rest():
    chosen = AdaptOverrides(knn_k=2, alpha=0.5, tf_midpoint_m=0.4)
    filled = chosen.or_defaults(knn_k=1, beta_m_per_rad=0.3)
    assert (filled.knn_k, filled.beta_m_per_rad) == (2, 0.3)   # the user's k wins over the index's
    settings = filled.settings(filled.task_params(task_params("book")))
    assert settings.params.knn_k == 2 and settings.params.beta_m_per_rad == 0.3
    assert settings.params.tf_midpoint_m == 0.4
    assert settings.params.tf_slope_per_m == task_params("book").tf_slope_per_m
    assert settings.alpha == 0.5 and settings.max_gap_s == AdaptSettings.max_gap_s


@pytest.mark.parametrize("overrides, message", [
    (AdaptOverrides(alpha=0.0), r"--alpha 0: must be in \(0, 1\]"),
    (AdaptOverrides(speed_fraction=2.0), r"--speed-fraction 2: must be in \(0, 1\]"),
    (AdaptOverrides(control_rate_hz=200.0), r"--control-rate 200: must be at most"),
])
def test_overrides_are_checked_naming_the_option(overrides, message):
    with pytest.raises(UsageError, match=message):
        overrides.settings(overrides.task_params(task_params("generic")))


def test_cli_options_reach_the_run_and_defaults_come_from_the_library(tmp_path):
    write_demoset(tmp_path / "demos.parquet", make_demos(ArmKinematics("left"), 3))
    build_index_file([tmp_path / "demos.parquet"], tmp_path / "demos.index", 0.1, 1)
    t, T = moving_head_track()
    write_head_track(tmp_path / "track.csv", clean_head_track(t, T, "track"))
    r = run_main("adapt", tmp_path / "demos.index", tmp_path / "track.csv", "-o",
                 tmp_path / "run", "--alpha", "0.5", "--max-gap", "0.3", "--rate", "50",
                 "--control-rate", "10", "--k", "2", "--no-plots", "--json")
    assert r.returncode == 0, r.stderr
    settings = json.loads((tmp_path / "run" / "summary.json").read_text())["settings"]
    assert (settings["alpha"], settings["max_gap_s"]) == (0.5, 0.3)
    assert (settings["output_rate_hz"], settings["control_rate_hz"]) == (50.0, 10.0)
    assert settings["params"]["knn_k"] == 2
    assert settings["pos_tol_m"] == AdaptSettings.pos_tol_m
    r = run_main("adapt", "--help")
    assert f"[default: {AdaptSettings.alpha}]" in r.stdout
    assert f"[default: {AdaptSettings.control_rate_hz}]" in r.stdout
