"""The sampled contact loop: its matrix, its verdicts against the simulator, the tuner."""

from __future__ import annotations

import json
import math
from dataclasses import replace

import numpy as np
import pytest

from cmffc import ConfigError
from cmffc.analysis.contact import LoopModel, loop_matrix, physical_peak_bound
from cmffc.analysis.design import static_error
from cmffc.cli import main
from cmffc.scenario import build, load
from cmffc.scenario import cases as paper
from cmffc.scenario.contact import analyse
from cmffc.studies.tuning import tune

MODEL = LoopModel(
    mass=10.0,
    cartesian_inertia=17.0,
    object_stiffness=1000.0,
    object_damping=0.0,
    stiffness=400.0,
    damping=200.0,
    force_gain=1.0,
    dt=0.01,
    servo_substeps=10,
    servo_bandwidth=300.0,
)


def stiff(km: float, case: str = "cmffc-critical", **more):
    return paper.scenario(case).replace(
        {"object.stiffness": km, "object.damping": km / 100, **more}
    )


def test_the_outer_pole_is_the_quasi_static_one_behind_a_fast_servo():
    # Behind a fast, stiff servo the tool reaches each command within the sample, so the
    # force read at k is K_eff X(k-1) and Eq. (5) gives X(k) = (phi - gamma Kf K_eff) X(k-1).
    m = MODEL
    kp = m.servo_bandwidth**2
    k_eff = 1.0 / (1.0 / m.object_stiffness + 1.0 / (m.mass * kp))
    phi = math.exp(-m.stiffness / m.damping * m.dt)
    gamma = (1.0 - phi) / m.stiffness
    expected = phi - gamma * m.force_gain * k_eff
    eigenvalues = np.linalg.eigvals(loop_matrix(m))
    nearest = eigenvalues[np.argmin(np.abs(eigenvalues - expected))]
    assert nearest.real == pytest.approx(expected, rel=0.02)
    assert abs(nearest.imag) < 1e-6


def test_a_sensor_delay_gives_the_quasi_static_second_order_pole():
    # one sample of delay: X(k) = phi X(k-1) - g X(k-2), g = gamma Kf K_eff, so the slow
    # outer pole is the larger root of z^2 - phi z + g
    m = replace(MODEL, delay=1)
    kp = m.servo_bandwidth**2
    k_eff = 1.0 / (1.0 / m.object_stiffness + 1.0 / (m.mass * kp))
    phi = math.exp(-m.stiffness / m.damping * m.dt)
    g = (1.0 - phi) / m.stiffness * m.force_gain * k_eff
    slow = max(np.roots([1.0, -phi, g]).real)
    matrix = loop_matrix(m)
    assert matrix.shape == (6, 6)
    eigenvalues = np.linalg.eigvals(matrix)
    nearest = eigenvalues[np.argmin(np.abs(eigenvalues - slow))]
    assert nearest.real == pytest.approx(slow, rel=0.02)


@pytest.mark.parametrize("km", [1e3, 1e4, 1e5])
def test_the_predicted_response_matches_the_simulation(km):
    built = build(stiff(km))
    a = analyse(built)
    s = built.run().summary()
    assert a.predicted.peak_force == pytest.approx(s.peak_force, rel=0.2)
    assert a.predicted.contact_losses == s.contact_losses
    assert a.stable


def test_an_unstable_verdict_is_a_run_that_never_settles():
    # Km = 1e6: Eq. (18) falls to its floor, the sampled loop's gain is far above one
    built = build(stiff(1e6))
    a = analyse(built)
    assert not a.stable
    assert a.spectral_radius > 10
    r = built.run()
    late = r.contact_force[r.t >= r.t[-1] - 1.0]
    assert np.ptp(late) > 0.5 or np.any(late == 0.0)


def test_the_physical_bound_has_its_soft_and_stiff_limits():
    v, dt, m = 0.0184, 0.01, 9.0
    soft = physical_peak_bound(v, dt, m, 100.0, 0.0)  # quarter period 0.47 s >> dt
    assert soft == pytest.approx(100.0 * v * dt, rel=0.01)
    hard = physical_peak_bound(v, dt, m, 1e8, 0.0)  # quarter period 0.47 ms << dt
    assert hard == pytest.approx(v * math.sqrt(1e8 * m), rel=1e-3)
    assert physical_peak_bound(v, dt, m, 1e3, 10.0) > physical_peak_bound(v, dt, m, 1e3, 0.0)


def test_analyse_prints_exactly_the_json_keys(capsys):
    assert main(["analyse", "cmffc-critical", "--json"]) == 0
    data = json.loads(capsys.readouterr().out)
    assert set(data) == {"stable", "spectral_radius", "damping_ratio", "predicted"}
    assert set(data["predicted"]) == {"peak_force", "overshoot_percent", "settling_time"}
    assert data["stable"] is True


def test_analyse_warns_when_the_guard_limit_is_below_the_first_impact(capsys, tmp_path):
    # at 18.4 mm/s a 1e5 N/m part gives an 18.4-N first impact; the default limit is 10 N
    text = paper.scenario_text("cmffc-critical")
    stiff = text.replace("stiffness = 1000.0 ", "stiffness = 100000.0 ").replace(
        "damping = 10.0 ", "damping = 1000.0 "
    )
    assert stiff != text
    path = tmp_path / "stiff.toml"
    path.write_text(stiff)
    assert main(["analyse", str(path)]) == 0
    out = capsys.readouterr().out
    assert "may reach 18.4 N, above safety.force_limit = 10 N" in out
    assert "approach at <= 10 mm/s" in out  # 18.4 mm/s x 10 N / 18.4 N: the bound is linear in v
    assert "raise safety.force_limit to >= 18.4 N" in out
    assert main(["analyse", "cmffc-critical"]) == 0  # 1.2 N on the paper's soft object
    assert "force_limit" not in capsys.readouterr().out


def test_analyse_refuses_what_it_does_not_model():
    with pytest.raises(ConfigError, match="type = 'cmffc'"):
        analyse(build(paper.scenario("hcc-critical")))


def test_tuned_damping_gives_the_paper_fig_8_claim_by_design():
    r = build(
        paper.scenario("cmffc-critical").replace({"controller.damping_policy": "tuned"})
    ).run()
    s = r.summary()
    assert s.overshoot_percent <= 2.0
    assert s.contact_losses == 0
    assert s.settling_time < 1.0


def test_the_tuned_design_has_a_small_static_error():
    spec = paper.scenario("cmffc-critical").replace({"controller.damping_policy": "tuned"})
    built = build(spec)
    assert built.scenario.controller.damping_policy == "tuned"
    assert abs(built.run().summary().steady_state_error) <= 0.015


def test_tune_keeps_the_simulated_peak_below_max_peak_and_writes_a_scenario(tmp_path, capsys):
    out = tmp_path / "tuned.toml"
    assert main(["tune", "cmffc-critical", "--max-peak", "1.3", "--write", str(out)]) == 0
    assert "approach speed" in capsys.readouterr().out
    spec, folder = load(out)
    assert spec.controller.damping_policy == "constant"
    s = build(spec, folder).run().summary()
    assert s.peak_force <= 1.3
    assert s.contact_losses == 0


# the slower tier (34 s): tune's --max-peak promise is checked fast by
# test_tune_keeps_the_simulated_peak_below_max_peak
@pytest.mark.slow
def test_tune_on_a_stiff_object_slows_the_approach():
    built = build(stiff(1e4))
    result = tune(built)
    assert result.approach_speed < built.approach.speed
    assert result.predicted.peak_force <= 1.2
    model = analyse(built).model
    assert static_error(model, result.design.stiffness, result.design.force_gain) <= 0.015


def test_the_object_model_is_what_the_controller_believes():
    spec = paper.scenario("cmffc-critical").replace(
        {
            "controller.damping_policy": "critical",
            "controller.object_model": {"stiffness": 1e4, "damping": 100.0},
        }
    )
    wrong = build(spec).run()
    right = build(paper.scenario("cmffc-critical")).run()
    assert wrong.damping[-1, 0] > 2 * right.damping[-1, 0]  # Eq. (18) with a 10x stiffer Km


# the slower tier: 14 s
@pytest.mark.slow
def test_the_contact_benchmark_writes_its_table_report_and_figures(tmp_path, capsys):
    import pandas as pd

    from cmffc.studies import contact_benchmark

    assert main(["benchmark", "contact", "--out", str(tmp_path), "--quick", "--workers", "2"]) == 0
    assert "meets every acceptance point in" in capsys.readouterr().out  # the verdict
    frame = pd.read_parquet(tmp_path / "contact.parquet")
    assert set(frame["row"]) == set(contact_benchmark.ROWS)
    assert len(frame) == 2 * len(contact_benchmark.ROWS)
    for name in ("CONTACT.md", "contact_peak.png", "contact_settling.png"):
        assert (tmp_path / name).exists()
    search = pd.read_parquet(tmp_path / "contact_search.parquet")  # nothing of it is lost
    assert len(search) == 2 * len(contact_benchmark.BD_GRID)
    soft = frame[(frame["km"] == 1e3) & (frame["row"] == "tuned")].iloc[0]
    assert soft["contact_losses"] == 0
    assert soft["overshoot_percent"] <= 2.0
    best = frame[(frame["km"] == 1e3) & (frame["row"] == "best-constant")].iloc[0]
    assert best["best_damping"] in contact_benchmark.BD_GRID
    assert "acceptance point" in (tmp_path / "CONTACT.md").read_text()


def test_the_search_prefers_a_damping_that_reaches_the_force_and_fd_is_no_overshoot():
    import pandas as pd

    from cmffc.studies import contact_benchmark as cb

    def row(name, peak, losses, settling, error=0.0):
        return {
            "km": 1e4,
            "fd": 50.0,
            "dt": 0.01,
            "speed": "paper",
            "delay": 0,
            "row": name,
            "error": "",
            "peak_force": peak,
            "contact_losses": losses,
            "settling_time": settling,
            "steady_state_error": error,
            "physical_bound": 3.3,
            "constant_damping": 1.0,
        }

    gentle = row("constant Bd 232", 24.6, 0, math.nan, -27.0)  # never reaches 50 N
    working = row("constant Bd 2321", 49.1, 1, 2.57)
    assert cb._best([gentle, working])["peak_force"] == 49.1
    best = cb._best([gentle])  # no Bd settles: it still wins
    assert best["peak_force"] == 24.6
    adaptive = row("adaptive", 50.0, 0, 0.23)
    ((_, failed),) = cb._adaptive_checks(pd.DataFrame([adaptive, best]))
    assert failed == []  # reaching Fd (50 N) is not a peak above the search's 24.6 N
    over = row("adaptive", 57.0, 0, 0.23)  # 1.14 Fd: above 1.1 Fd + 0.02 Fd
    ((_, failed),) = cb._adaptive_checks(pd.DataFrame([over, best]))
    assert any(f.startswith("peak above") for f in failed)


def test_the_admittance_baseline_regulates_the_force_on_a_soft_object():
    from cmffc.control.admittance import Admittance
    from cmffc.sim.loop import simulate

    built = build(paper.scenario("cmffc-critical"))
    controller = Admittance(built.robot, built.supervisor, built.settings.dt)
    r = simulate(
        built.robot, built.plane, controller, built.q0, servo=built.servo, settings=built.settings
    )
    assert r.contact_force[-1] == pytest.approx(1.0, abs=0.01)  # K = 0: no servo offset
    with pytest.raises(ConfigError, match="mass"):
        Admittance(built.robot, built.supervisor, 0.01, mass=0.0)


def test_the_benchmark_guard_limit_stays_above_the_unavoidable_first_impact():
    from cmffc.analysis.contact import physical_peak_bound
    from cmffc.studies import contact_benchmark as cb

    mass = cb._contact_mass()
    # soft: the physical bound is far under 10 Fd, the limit is 10 Fd
    assert cb.guard_limit(1e3, 1.0, 0.004, cb.PAPER_SPEED) == 10.0
    # stiff: a 10-N limit would trip at the first sample of every row (18.4 N at 1e5 N/m)
    bound = physical_peak_bound(cb.PAPER_SPEED, 0.004, mass, 1e5, 1e3)
    assert bound > 10.0
    assert cb.guard_limit(1e5, 1.0, 0.004, cb.PAPER_SPEED) == pytest.approx(2.0 * bound)
    base = cb._base({"km": 1e5, "fd": 1.0, "dt": 0.004, "speed": "paper"}, cb.PAPER_SPEED)
    assert base["safety.force_limit"] == pytest.approx(2.0 * bound)
    assert base["safety.max_force_reading"] > base["safety.force_limit"]


def test_tune_on_an_adaptive_scenario_says_tune_not_analyse(tmp_path, capsys):
    text = paper.scenario_text("cmffc-critical").replace(
        'damping_policy = "critical"', 'damping_policy = "adaptive"'
    )
    path = tmp_path / "adaptive.toml"
    path.write_text(text)
    assert main(["tune", str(path)]) == 2
    error = capsys.readouterr().err
    assert error.startswith("cmffc: error: tune: damping_policy = 'adaptive'")


def test_analyse_takes_an_adaptive_scenario_at_its_prior(capsys, tmp_path):
    from cmffc.scenario.contact import loop_model
    from cmffc.scenario.policies import ADAPTIVE_PRIOR

    spec = paper.scenario("cmffc-critical").replace({"controller.damping_policy": "adaptive"})
    built = build(spec)
    model, _, _ = loop_model(built)
    assert (model.object_stiffness, model.object_damping) == ADAPTIVE_PRIOR  # not [object]
    assert model.stiffness == 0.0  # Kd = 0 in the adaptive force mode
    assert analyse(built).stable
    path = tmp_path / "adaptive.toml"
    path.write_text(
        paper.scenario_text("cmffc-critical").replace(
            'damping_policy = "critical"', 'damping_policy = "adaptive"'
        )
    )
    assert main(["analyse", str(path)]) == 0  # it used to refuse
    assert "analysed at its prior" in capsys.readouterr().out
