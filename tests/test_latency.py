"""Latency: delays in the plant, the analysis with them, the tuner's promises, the fit."""

from __future__ import annotations

import math

import numpy as np
import pytest
import tomli_w

from cmffc import ConfigError
from cmffc.analysis.contact import delay_gain_limit
from cmffc.analysis.latency import fit_latency, servo_response
from cmffc.cli import main
from cmffc.drivers.latency import INTERFACE_LATENCY, StepTest, assumed_latency
from cmffc.scenario import build, load
from cmffc.scenario import cases as paper
from cmffc.scenario.contact import analyse
from cmffc.sim.plant import DelayLine


def press(**changes):
    return paper.scenario("cmffc-critical").replace({"simulation.duration": 3.0, **changes})


def test_a_command_delay_shifts_the_free_space_approach_by_that_many_samples():
    # Before contact the command does not depend on the measured pose, so a delay of two
    # samples is the undelayed motion two samples later (the servo holds the start meanwhile).
    now = build(press()).run()
    late = build(press(**{"simulation.command_delay": 0.02})).run()
    contact = int(np.argmax(now.contact_force > 0))
    assert contact > 100
    moved = np.linalg.norm(now.position[contact - 1] - now.position[0])
    assert moved > 0.01  # the approach did move the tool
    np.testing.assert_allclose(
        late.position[2:contact], now.position[: contact - 2], rtol=0, atol=1e-9
    )
    np.testing.assert_allclose(
        late.position[:3], np.repeat(now.position[:1], 3, axis=0), atol=1e-12
    )
    # the controller's commands are the same: only their arrival is late
    np.testing.assert_allclose(
        late.command_position[:contact], now.command_position[:contact], atol=1e-12
    )
    assert int(np.argmax(late.contact_force > 0)) in (contact + 2, contact + 1)


def test_a_sensor_delay_shows_the_controller_the_force_of_that_many_samples_ago():
    now = build(press()).run()
    late = build(press(**{"sensor.delay": 0.01, "sensor.tare_samples": 0})).run()
    first_now = int(np.argmax(now.contact_force > 0))
    # until the controller has seen the contact the two runs are one: the command of a
    # sample is computed from the (older) reading, so they part one sample after contact
    assert first_now > 10
    np.testing.assert_allclose(
        late.position[: first_now + 1], now.position[: first_now + 1], atol=1e-12
    )
    # the force the controller saw at k is the one at k - 1, so the command reacts a sample late
    assert not np.allclose(
        late.command_position[first_now + 1], now.command_position[first_now + 1]
    )


@pytest.mark.parametrize(
    ("key", "value"),
    [
        ("simulation.command_delay", -0.01),
        ("simulation.command_delay", 2.0),
        ("sensor.delay", -1.0),
    ],
)
def test_a_bad_delay_is_refused_naming_its_key(key, value):
    with pytest.raises(ConfigError, match=key.split(".")[1]):
        build(press(**{key: value}))


def test_a_delay_rounds_to_the_servo_period():
    built = build(press(**{"simulation.command_delay": 0.0214}))  # servo at 1 kHz
    assert built.settings.command_delay_steps == 21


def test_hcc_refuses_a_command_delay():
    spec = paper.scenario("hcc-critical").replace({"simulation.command_delay": 0.01})
    with pytest.raises(ConfigError, match="command_delay"):
        build(spec)


def test_delay_line_holds_its_initial_value_until_the_first_arrives():
    line: DelayLine[int] = DelayLine(2, initial=-1)
    line.send(0, 10)
    line.send(1, 11)
    assert [line.at(t) for t in (0, 1, 2, 3, 4)] == [-1, -1, 10, 11, 11]
    with pytest.raises(ConfigError, match="whole number"):
        DelayLine(-1)


@pytest.mark.parametrize("d", [0, 1, 2, 3, 5])
def test_the_delay_gain_limit_is_where_the_delayed_integrator_loses_stability(d):
    # x(k+1) = x(k) - g x(k-d): characteristic polynomial z^(d+1) - z^d + g
    limit = delay_gain_limit(d)
    assert limit == pytest.approx(2.0 * math.sin(math.pi / (2 * (2 * d + 1))))

    def radius(g: float) -> float:
        poly = np.zeros(d + 2)
        poly[0], poly[1] = 1.0, -1.0
        poly[-1] += g
        return float(np.max(np.abs(np.roots(poly))))

    assert radius(0.99 * limit) < 1.0 < radius(1.01 * limit)


def test_analyse_names_the_issue_s_verdicts_at_one_and_two_samples():
    # Km = 1e4, constant Bd = 200 at 10 ms: well damped without delay, ringing at one
    # sample, unstable at two (the issue's measurement, now with the delay in the plant)
    base = {
        "object.stiffness": 1e4,
        "object.damping": 100.0,
        "controller.damping_policy": "constant",
        "controller.damping": 200.0,
    }
    verdicts = [
        analyse(build(press(**base, **{"simulation.command_delay": d * 0.01}))) for d in (0, 1, 2)
    ]
    assert verdicts[0].stable
    assert verdicts[1].stable
    assert not verdicts[2].stable
    assert verdicts[1].damping_ratio < 0.2 < verdicts[0].damping_ratio
    # the simulation agrees: two samples of delay never settle
    r = build(press(**base, **{"simulation.command_delay": 0.02, "simulation.duration": 3.0})).run()
    late = r.contact_force[r.t >= r.t[-1] - 1.0]
    assert np.ptp(late) > 0.05 * r.desired_force or np.any(late == 0.0)


def test_the_predicted_peak_follows_the_delay_and_the_simulation():
    spec = press(**{"object.stiffness": 1e4, "object.damping": 100.0})
    peaks = []
    for d in (0, 1, 2):
        built = build(
            spec.replace({"simulation.command_delay": d * 0.01, "simulation.duration": 3.0})
        )
        a = analyse(built)
        s = built.run().summary()
        assert a.predicted.peak_force == pytest.approx(s.peak_force, rel=0.1)
        peaks.append(a.predicted.peak_force)
    assert peaks[0] < peaks[1] < peaks[2]  # more lag, a harder first peak


# the slower tier (38 s: tune with delay): the peak it predicts is checked fast in
# test_the_predicted_peak_follows_the_delay_and_the_simulation
@pytest.mark.slow
def test_tune_with_two_samples_of_delay_keeps_its_promises(tmp_path, capsys):
    # the issue's acceptance: Km 1e4 at 10 ms with a 20-ms command delay, through the CLI
    spec = press(
        **{
            "object.stiffness": 1e4,
            "object.damping": 100.0,
            "simulation.command_delay": 0.02,
            "simulation.duration": 4.0,
        }
    )
    source, tuned = tmp_path / "delayed.toml", tmp_path / "tuned.toml"
    source.write_text(tomli_w.dumps(spec.model_dump(mode="json", exclude_none=True)))
    assert main(["tune", str(source), "--max-peak", "1.2", "--write", str(tuned)]) == 0
    capsys.readouterr()
    again, folder = load(tuned)
    assert again.simulation.command_delay == pytest.approx(0.02)
    built = build(again, folder)
    s = built.run().summary()
    fd = built.scenario.controller.desired_force
    assert s.peak_force <= 1.2 * fd
    assert s.contact_losses == 0
    assert math.isfinite(s.settling_time)
    a = analyse(built)
    assert a.stable
    assert a.predicted.peak_force == pytest.approx(s.peak_force, rel=0.1)
    # and the design was judged with the lag in the loop: well damped with it
    from dataclasses import replace

    from cmffc.analysis.design import well_damped
    from cmffc.scenario.contact import loop_model

    model, _, _ = loop_model(built, 0)
    assert model.command_delay == 20  # servo periods: the 20 ms are in the design's loop
    c = again.controller
    gains = replace(
        model, damping=c.damping[0], stiffness=c.stiffness[0], force_gain=c.force_gain[0]
    )
    assert well_damped(gains)[1]


def test_fit_latency_recovers_a_known_delay_and_bandwidth():
    dt, servo = 0.004, 0.001
    test = StepTest(np.eye(4), np.array([0.0, 0.0, 1.0]), 5e-4, 0.1, 0.02, dt)
    command = np.array([test.position(k * dt)[2] for k in range(120)])
    for delay, bandwidth in ((0, 50.0), (8, 50.0), (13, 35.0), (40, 80.0)):
        response = servo_response(command, dt, servo, bandwidth, delay)
        fit = fit_latency(command, response, dt, servo)
        assert fit.command_delay == pytest.approx(delay * servo, abs=1e-12)
        assert fit.bandwidth == pytest.approx(bandwidth, rel=0.01)
        assert fit.residual < 1e-3 * fit.amplitude
        assert fit.well_determined


def test_fit_latency_says_when_noise_hides_the_bandwidth():
    dt, servo = 0.004, 0.001
    test = StepTest(np.eye(4), np.array([1.0, 0.0, 0.0]), 5e-4, 0.1, 0.02, dt)
    command = np.array([test.position(k * dt)[0] for k in range(120)])
    response = servo_response(command, dt, servo, 50.0, 8)
    noisy = response + np.random.default_rng(3).normal(0.0, 20e-6, response.size)
    fit = fit_latency(command, noisy, dt, servo)
    assert fit.command_delay == pytest.approx(0.008, abs=dt)  # the lag still shows
    assert not fit.well_determined  # but 20 um of noise hides the servo's small error


@pytest.mark.parametrize(
    ("args", "match"),
    [
        ((np.zeros(5), np.zeros(5), 0.004), ">= 10 cycles"),
        ((np.zeros(20), np.zeros(20), 0.004), "did not move"),
        ((np.arange(20.0), np.full(20, np.nan), 0.004), "not finite"),
        ((np.arange(20.0), np.arange(20.0), -1.0), "dt = -1.0"),
        ((np.arange(20.0), np.arange(20.0), 0.004, 0.01), "servo_period"),
    ],
)
def test_fit_latency_refuses_what_it_cannot_fit(args, match):
    with pytest.raises(ConfigError, match=match):
        fit_latency(*args)


def test_step_test_is_smooth_and_refuses_a_bad_step():
    test = StepTest(np.eye(4), np.array([0.0, 2.0, 0.0]), 1e-3, 0.1, 0.04, 0.004)
    y = np.array([test.position(t)[1] for t in np.arange(0.0, 0.3, 0.001)])
    assert y[0] == 0.0
    assert y[-1] == pytest.approx(1e-3)
    assert np.all(np.diff(y) >= 0.0)
    assert np.max(np.diff(y)) < 1e-3 * 1.9 * 0.001 / 0.04 + 1e-12  # peak speed 15/8 of mean
    with pytest.raises(ConfigError, match="axis"):
        StepTest(np.eye(4), np.zeros(3), 1e-3, 0.1, 0.04, 0.004)
    with pytest.raises(ConfigError, match="ramp"):
        StepTest(np.eye(4), np.ones(3), 1e-3, 0.1, 0.0, 0.004)


def test_every_interface_states_its_assumed_latency_and_its_source():
    assert set(INTERFACE_LATENCY) == {"rsi", "egm", "rtde"}
    for latency in INTERFACE_LATENCY.values():
        assert latency.command_delay > 0.0
        assert latency.source
    line = assumed_latency("rsi", 0.0, 0.0)
    assert "typically lags 4 ms" in line
    assert "identify-latency" in line
    assert "identify-latency" not in assumed_latency("rsi", 0.008, 0.0)


def test_the_adaptive_fit_pairs_a_late_reading_with_the_motion_it_measured():
    # a reading 2 samples old paired with the motion now took the fitted Bm from 100 to
    # 13 N s/m; paired with the motion of 2 samples before it is the object's
    spec = press(
        **{
            "object.stiffness": 1e4,
            "object.damping": 100.0,
            "controller.damping_policy": "adaptive",
            "simulation.dt": 0.004,
            "simulation.servo_substeps": 4,
            "sensor.delay": 0.008,
            "sensor.tare_samples": 0,
        }
    )
    r = build(spec).run()
    known = np.flatnonzero(np.isfinite(r.object_stiffness_estimate))
    assert r.object_stiffness_estimate[known[-1]] == pytest.approx(1e4, rel=0.02)
    assert r.object_damping_estimate[known[-1]] == pytest.approx(100.0, rel=0.05)
    s = r.summary()
    assert s.contact_losses == 0
    assert math.isfinite(s.settling_time)


def test_a_design_exists_for_an_egm_lag_and_its_force_does_not_ring():
    # 20 ms of lag at 4 ms (5 samples, ABB EGM's assumed): the delay leaves fast ringing
    # poles no damping removes; the design lets them through when they die out 4x faster
    # than the force settles, and the simulated force indeed rises without ringing
    from cmffc.analysis.design import design
    from cmffc.scenario.contact import loop_model
    from cmffc.scenario.policies import with_design

    spec = press(
        **{
            "object.stiffness": 1e4,
            "object.damping": 100.0,
            "simulation.dt": 0.004,
            "simulation.servo_substeps": 4,
            "simulation.command_delay": 0.02,
            "controller.switch_transfer": "offset",
            "approach.speed": 0.002,
            "simulation.duration": 14.0,
        }
    )
    model, _, _ = loop_model(build(spec), 0)
    gains = design(model)
    assert gains.bandwidth > 5.0  # 1/s: not the 0.007/s the strict pole rule left
    r = build(with_design(spec, gains)).run()
    s = r.summary()
    assert s.contact_losses == 0
    assert math.isfinite(s.settling_time)
    after = r.contact_force[r.t >= s.contact_time + s.settling_time]
    fd = r.desired_force
    assert np.ptp(after) < 0.04 * fd  # it stays in the settling band: no ringing
