"""Scenario files: the shipped cases, the CLI around them, and refused input."""

from __future__ import annotations

import pytest

from cmffc import ConfigError, paper
from cmffc.cli import main
from cmffc.scenario import build, load, loads

BASE = paper.scenario_text("cmffc-critical")


def test_every_shipped_case_validates_and_builds():
    for case in paper.CASES:
        spec = paper.scenario(case)
        assert spec.name == case
        build(spec)


def test_scenario_command_prints_a_file_that_simulate_runs(tmp_path, capsys):
    assert main(["scenario", "hcc-critical"]) == 0
    path = tmp_path / "mine.toml"
    path.write_text(capsys.readouterr().out)
    assert load(path)[0].name == "hcc-critical"
    assert main(["simulate", str(path), "--out", str(tmp_path / "o")]) == 0
    assert (tmp_path / "o" / "hcc-critical.csv").exists()
    assert main(["simulate", str(path), "--out", str(tmp_path / "o")]) == 0  # ours: rewritten


def test_unknown_case_is_a_config_error():
    with pytest.raises(ConfigError, match="unknown case 'nope'"):
        paper.scenario_text("nope")


@pytest.mark.parametrize(
    ("old", "new", "match"),
    [
        ("stiffness = 1000.0", "stifness = 1000.0", r"object\.stifness: Extra inputs"),
        ("stiffness = 1000.0", "stiffness = -1000.0", r"object\.stiffness"),
        ("dt = 0.01", "dt = 0.0", r"simulation\.dt"),
        ("servo_substeps = 10", "servo_substeps = 0", r"simulation\.servo_substeps"),
        ('type = "cmffc"', 'type = "pid"', r"controller\.type"),
        ("force_gain = 1.0", 'force_gain = "one"', r"controller\.force_gain"),
        ("desired_force = 1.0", "desired_force = nan", r"controller\.desired_force"),
    ],
)
def test_bad_values_name_the_file_and_key_path(old, new, match):
    assert old in BASE
    with pytest.raises(ConfigError, match=match) as info:
        loads(BASE.replace(old, new, 1), "bad.toml")
    assert str(info.value).startswith("bad.toml: ")


def test_broken_toml_is_a_config_error():
    with pytest.raises(ConfigError, match="not valid TOML"):
        loads("name = ", "x.toml")


def test_missing_file_is_one_line_and_status_2(tmp_path, capsys):
    assert main(["simulate", str(tmp_path / "none.toml"), "--out", str(tmp_path / "o")]) == 2
    assert "cannot read scenario file" in capsys.readouterr().err


def test_non_empty_foreign_output_directory_needs_force(tmp_path, capsys):
    out = tmp_path / "o"
    out.mkdir()
    (out / "thesis.tex").write_text("precious")
    assert main(["reproduce", "--out", str(out), "--no-study"]) == 2
    assert "--force" in capsys.readouterr().err
    assert (out / "thesis.tex").read_text() == "precious"


def test_cmffc_controller_needs_a_servo_section():
    text = BASE[: BASE.index("[servo]")] + BASE[BASE.index("[simulation]") :]
    with pytest.raises(ConfigError, match=r"\[servo\]"):
        build(loads(text))
