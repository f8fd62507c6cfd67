"""Scenario files: the shipped cases, the CLI around them, and refused input."""

from __future__ import annotations

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from cmffc import ConfigError
from cmffc.cli import main
from cmffc.scenario import build, load, loads
from cmffc.scenario import cases as paper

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
        (
            "stiffness = 1000.0",
            "stifness = 1000.0",
            r"object\.stifness: unknown key of object\.shape = 'plane'",
        ),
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


@pytest.mark.parametrize(
    ("old", "new", "match"),
    [
        ("q0_deg = [0.0, 45.0, -180.0", "q0_deg = [0.0, 45.0, -250.0", r"q0_deg\[2\] = -250.0 deg"),
        ("distance = 0.02 ", "distance = 0.2 ", r"reaches the object .* after the end of the run"),
        (
            "q0_deg = [0.0, 45.0, -180.0, 0.0, 45.0",
            "q0_deg = [0.0, 45.0, -180.0, 0.0, 0.0",
            "singular",
        ),
        (
            "q0_deg = [0.0, 45.0, -180.0, 0.0, 45.0, 0.0]",
            "q0_deg = [0.0, 45.0, -180.0]",
            "3 angles for a 6-joint arm",
        ),
    ],
)
def test_build_refuses_what_the_schema_cannot_see(old, new, match):
    assert old in BASE
    with pytest.raises(ConfigError, match=match):
        build(loads(BASE.replace(old, new, 1)))


def test_selection_matrix_must_be_zeros_and_ones_with_a_force_axis():
    ok = loads(BASE.replace("force_axes = [0]", "selection = [0, 1, 1, 1, 1, 1]"))
    assert ok.controller.force_axes == [0]
    with pytest.raises(ConfigError, match="selection"):
        loads(BASE.replace("force_axes = [0]", "selection = [0.5, 1, 1, 1, 1, 1]"))
    with pytest.raises(ConfigError, match="no 0"):
        loads(BASE.replace("force_axes = [0]", "selection = [1, 1, 1, 1, 1, 1]"))
    with pytest.raises(ConfigError, match="differ"):
        loads(BASE.replace("force_axes = [0]", "force_axes = [1]\nselection = [0, 1, 1, 1, 1, 1]"))
    with pytest.raises(ConfigError, match="twice"):
        loads(BASE.replace("force_axes = [0]", "force_axes = [0, 0]"))


def test_a_safety_section_on_a_torque_controller_is_refused():
    text = paper.scenario_text("hcc-critical") + "\n[safety]\nforce_limit = 5.0\n"
    with pytest.raises(ConfigError, match="safety"):
        build(loads(text))


def test_safety_limits_come_from_the_scenario():
    text = BASE + "\n[safety]\nforce_limit = 4.0\nmax_speed = 0.1\n"
    guard = build(loads(text)).controller
    assert guard.limits.force_limit == 4.0
    assert guard.limits.max_step == pytest.approx(0.1 * 0.01)
    off = build(loads(BASE + "\n[safety]\nenabled = false\n")).controller
    assert type(off).__name__ == "CartesianCmffc"


_VALUES = st.one_of(
    st.none(),
    st.booleans(),
    st.integers(-10, 10),
    st.floats(allow_nan=True),
    st.text(max_size=5),
    st.lists(st.floats(-1e3, 1e3), max_size=7),
)


@settings(max_examples=150, deadline=None)
@given(data=st.data())
def test_broken_scenario_files_give_a_config_error_or_a_valid_scenario(data):
    import tomllib

    import tomli_w

    doc = tomllib.loads(BASE)
    section = data.draw(st.sampled_from(sorted(k for k, v in doc.items() if isinstance(v, dict))))
    action = data.draw(st.sampled_from(["delete", "replace", "add"]))
    keys = sorted(doc[section])
    if action == "delete":
        del doc[section][data.draw(st.sampled_from(keys))]
    elif action == "replace":
        value = data.draw(_VALUES)
        key = data.draw(st.sampled_from(keys))
        if value is None:
            del doc[section][key]
        else:
            doc[section][key] = value
    else:
        doc[section][data.draw(st.text("abcxyz_", min_size=1, max_size=8))] = 1.0
    text = tomli_w.dumps(doc)
    # Either it is refused with a ConfigError that names the file, or it is a valid
    # scenario whose build may still refuse it with a ConfigError; nothing else escapes.
    message = ""
    try:
        build(loads(text, "fuzz.toml"))
    except ConfigError as e:
        message = str(e)
    if message and "fuzz.toml" not in message:
        # a refusal at build time names what to change: a scenario key (found by
        # hypothesis: object.direction = [0, 0, 1] is refused naming
        # controller.force_axes and object.direction)
        keys = [f"{name}." for name in doc] + ["approach", "q0_deg", "safety", "servo", "robot"]
        assert any(word in message for word in keys), message


def test_ctrl_c_leaves_no_output_that_looks_complete(tmp_path, monkeypatch, capsys):
    import cmffc.studies.report

    def interrupted(*args, **kwargs):
        raise KeyboardInterrupt

    monkeypatch.setattr(cmffc.studies.report, "_write_summary_csv", interrupted)
    out = tmp_path / "o"
    assert main(["reproduce", "--out", str(out), "--no-study"]) == 130
    assert "interrupted" in capsys.readouterr().err
    assert sorted(p.name for p in out.iterdir()) == [".cmffc-output"]


def test_an_unwritable_output_is_one_line_and_status_2(tmp_path, capsys):
    blocker = tmp_path / "file"
    blocker.write_text("x")
    assert main(["reproduce", "--out", str(blocker), "--no-study"]) == 2
    assert "not a directory" in capsys.readouterr().err


def test_whole_numbers_are_accepted_for_floats_but_booleans_are_not():
    text = BASE.replace("stiffness = 400.0", "stiffness = 400")
    assert loads(text).controller.stiffness == 400.0
    with pytest.raises(ConfigError, match=r"controller\.stiffness"):
        loads(BASE.replace("stiffness = 400.0", "stiffness = true"))
    with pytest.raises(ConfigError, match="contact_threshold"):
        loads(BASE.replace("contact_threshold = 0.05", "contact_threshold = 2.0"))


def test_a_contact_threshold_within_the_sensor_noise_is_refused_with_the_fix():
    from cmffc.scenario import cases as paper

    spec = paper.scenario("cmffc-critical")
    with pytest.raises(ConfigError) as e:
        spec.replace({"sensor.noise": 0.05})  # the threshold is 0.05 N: one sigma
    message = str(e.value)
    assert "controller.contact_threshold = 0.05 N" in message
    assert "5 x sensor.noise = 0.25 N" in message
    assert "at least 0.25 N" in message
    assert "{" not in message  # a check across sections does not dump the scenario
    fixed = spec.replace({"sensor.noise": 0.05, "controller.contact_threshold": 0.25})
    assert fixed.controller.contact_threshold == 0.25
    assert spec.replace({"sensor.noise": 0.01}).sensor is not None  # 5 sigma: allowed


def test_an_integration_step_too_long_for_the_contact_is_refused_with_the_fix():
    from cmffc.scenario import build
    from cmffc.scenario import cases as paper

    spec = paper.scenario("cmffc-critical").replace(
        {"object.stiffness": 1e12, "object.damping": 1e10}
    )
    with pytest.raises(ConfigError, match=r"raise simulation\.integration_substeps to at least"):
        build(spec)


def test_a_servo_too_fast_for_its_rate_is_refused():
    from cmffc.scenario import build
    from cmffc.scenario import cases as paper

    spec = paper.scenario("cmffc-critical").replace({"servo.bandwidth": 1e12})
    with pytest.raises(ConfigError, match=r"lower servo\.bandwidth"):
        build(spec)


def test_a_diverging_run_says_so_with_the_likely_cause_not_a_singularity():
    from cmffc import SimulationDiverged
    from cmffc.scenario import build
    from cmffc.scenario import cases as paper

    spec = paper.scenario("hcc-critical").replace(
        {"object.stiffness": 1e5, "object.damping": 1e3, "simulation.duration": 2.5}
    )
    built = build(spec)
    assert "HCC force loop in contact is unstable" in built.divergence_hint
    with pytest.raises(SimulationDiverged, match="diverged") as info:
        built.run()
    assert "singular" not in str(info.value)
    assert "likely cause: the HCC force loop" in str(info.value)
    assert 1.0 < info.value.t < 2.5


def test_the_linear_check_passes_the_shipped_cases():
    from cmffc.scenario import build
    from cmffc.scenario import cases as paper

    for case in paper.CASES:
        assert "is unstable at" not in build(paper.scenario(case)).divergence_hint


def test_the_json_schema_has_every_key_with_its_unit():
    from cmffc.scenario import json_schema

    schema = json_schema()
    obj = schema["$defs"]["PlaneSpec"]["properties"]
    assert obj["stiffness"]["unit"] == "N/m"
    assert obj["stiffness"]["exclusiveMinimum"] == 0
    assert "description" in obj["damping"]


def test_force_axes_that_miss_the_object_normal_are_refused_with_the_fix():
    from cmffc.scenario import build
    from cmffc.scenario import cases as paper

    tilted = paper.scenario("cmffc-critical").replace(
        {"object.direction": [1.0, 0.0, -1.0], "controller.force_axes": [2]}
    )
    with pytest.raises(ConfigError, match=r"45\.0 deg off the force axes \[2\]") as info:
        build(tilted)
    assert "force_axes = [0, 2]" in str(info.value)


def test_simulate_takes_a_shipped_case_name(tmp_path, capsys):
    from cmffc.cli import main

    assert main(["simulate", "cmffc-critical", "--out", str(tmp_path / "o")]) == 0
    assert (tmp_path / "o" / "cmffc-critical.csv").exists()
    assert "peak_force" in capsys.readouterr().out


def test_a_substrate_makes_the_object_layered_and_bad_values_name_their_key():
    spec = paper.scenario("cmffc-critical").replace(
        {"object.substrate": {"depth": 5e-4, "stiffness": 1e5, "damping": 1e3}}
    )
    built = build(spec)
    assert built.plane.layer_depth == 5e-4
    assert built.plane.hardest == (1e5, 1e3)
    with pytest.raises(ConfigError, match=r"object\.substrate\.depth"):
        spec.replace({"object.substrate.depth": -1.0})
    with pytest.raises(ConfigError, match=r"object\.substrate\.stiffnes"):
        spec.replace({"object.substrate.stiffnes": 1e5})


def test_a_new_shape_drops_the_old_shapes_keys_but_not_those_given_with_it():
    from cmffc.scenario import cases as paper

    spec = paper.scenario("polish-plane-ur5")
    circle = spec.replace({"path.shape": "circle", "path.radius": 0.04})
    assert circle.path.shape == "circle"
    assert circle.path.speed == spec.path.speed  # the keys both shapes have are kept
    with pytest.raises(ConfigError, match=r"path\.length: unknown key of path\.shape"):
        spec.replace({"path.shape": "circle", "path.radius": 0.04, "path.length": 0.1})


def test_an_object_normal_off_the_force_axes_is_refused_naming_the_keys():
    # the draw with which hypothesis found the fuzz test's list of key words too short
    import tomllib

    import tomli_w

    doc = tomllib.loads(BASE)
    doc["object"]["direction"] = [0.0, 0.0, 1.0]
    with pytest.raises(ConfigError, match=r"controller\.force_axes.*object\.direction"):
        build(loads(tomli_w.dumps(doc), "fuzz.toml"))
