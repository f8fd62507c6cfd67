"""The adaptive policy: the object estimator, and damping that never reads the true object."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from cmffc import ConfigError
from cmffc.control.adaptive import AdaptiveDamping
from cmffc.control.estimator import EstimatorSettings, ObjectEstimator
from cmffc.scenario import build
from cmffc.scenario import cases as paper
from cmffc.scenario.policies import adaptive_policy


def test_the_estimator_recovers_a_spring_damper_from_contact_samples(rng):
    est = ObjectEstimator()
    km, bm, surface = 4.0e3, 40.0, 0.4312
    for k in range(200):
        s = surface + 1e-3 * (1.0 - np.exp(-k / 40.0)) + 1e-5 * rng.standard_normal()
        speed = 0.05 * np.exp(-k / 40.0) + 1e-4 * rng.standard_normal()
        est.update(s, speed, km * (s - surface) + bm * speed)
    assert est.stiffness == pytest.approx(km, rel=0.01)
    assert est.damping == pytest.approx(bm, rel=0.05)
    assert est.converged


def test_the_estimator_ignores_samples_without_contact_or_motion():
    est = ObjectEstimator()
    est.update(0.1, 0.0, 0.0)  # no contact force
    assert est.updates == 0
    est.update(0.1, 0.0, 1.0)
    est.update(0.1, 0.0, 1.0)  # the tool did not move: no excitation
    assert est.updates == 1
    assert not est.converged


def test_a_bad_forgetting_factor_is_refused():
    with pytest.raises(ConfigError, match="forgetting"):
        EstimatorSettings(forgetting=1.5)


def test_the_adaptive_policy_does_not_depend_on_the_true_object():
    spec = paper.scenario("cmffc-critical").replace({"controller.damping_policy": "adaptive"})
    a, b = (build(spec.replace({"object.stiffness": km})) for km in (1e3, 1e5))
    pa = adaptive_policy(a.scenario, a.robot, a.q0, a.approach)
    pb = adaptive_policy(b.scenario, b.robot, b.q0, b.approach)
    np.testing.assert_array_equal(pa.settings.damping_table, pb.settings.damping_table)
    assert pa.settings.prior_damping == pb.settings.prior_damping


@pytest.mark.parametrize("km", [1e3, 1e4])
def test_adaptive_estimates_the_object_and_settles(km):
    spec = paper.scenario("cmffc-critical").replace(
        {
            "controller.damping_policy": "adaptive",
            "object.stiffness": km,
            "object.damping": km / 100,
        }
    )
    r = build(spec).run()
    estimate = r.object_stiffness_estimate[np.isfinite(r.object_stiffness_estimate)]
    assert estimate[-1] == pytest.approx(km, rel=0.01)
    assert r.object_damping_estimate[-1] == pytest.approx(km / 100, rel=0.05)
    s = r.summary()
    assert s.settling_time < 1.0
    assert abs(s.steady_state_error) <= 0.02


def test_adaptive_needs_the_cartesian_cmffc():
    spec = paper.scenario("hcc-critical").replace({"controller.damping_policy": "adaptive"})
    with pytest.raises(ConfigError, match="adaptive"):
        build(spec)


@pytest.mark.parametrize("km", [1e5, 1e6])
def test_adaptive_presses_stiff_objects_without_a_steady_state_error(km):
    # the force mode integrates (Kd = 0 there), so neither the object's nor the servo's
    # stiffness leaves an error: the paper's balanced position would leave about 1.7 %
    spec = paper.scenario("cmffc-critical").replace(
        {
            "controller.damping_policy": "adaptive",
            "object.stiffness": km,
            "object.damping": km / 100,
            "approach.speed": 0.002,
            "simulation.duration": 14.0,
            "simulation.dt": 0.004,
            "simulation.servo_substeps": 4,
        }
    )
    built = build(spec)
    r = built.run()
    s = r.summary()
    assert abs(s.steady_state_error) <= 0.005
    assert s.settling_time <= 2.0
    # the first impact is what 2 mm/s gives; a bounce is met again at a gentle speed
    from cmffc.analysis.contact import physical_peak_bound
    from cmffc.scenario.contact import loop_model

    mass = loop_model(build(spec.replace({"controller.damping_policy": "constant"})), 0)[0].mass
    assert s.peak_force <= 1.1 * physical_peak_bound(0.002, 0.004, mass, km, km / 100)
    estimate = r.object_stiffness_estimate[np.isfinite(r.object_stiffness_estimate)]
    assert estimate[-1] == pytest.approx(km, rel=0.05)


def _policy():
    spec = paper.scenario("cmffc-critical").replace({"controller.damping_policy": "adaptive"})
    built = build(spec)
    return adaptive_policy(built.scenario, built.robot, built.q0, built.approach), spec


def test_the_adaptive_damping_falls_gradually_in_contact_and_rises_at_once():
    from cmffc.control.adaptive import DAMPING_FALL

    policy, _ = _policy()
    base, force_mode = np.full(6, 20.0), np.zeros(6)
    policy._state.in_contact = True  # the rule alone, as in contact
    first = policy._apply(base, force_mode)[0]
    assert first == pytest.approx(policy.settings.prior_damping)
    policy._state.design_stiffness = 100.0  # a soft object: its design is far below the prior's
    target = policy.design_damping(100.0)
    assert target < DAMPING_FALL**3 * first
    seen = [policy._apply(base, force_mode)[0] for _ in range(3)]
    np.testing.assert_allclose(seen, first * DAMPING_FALL ** np.arange(1, 4), rtol=1e-12)
    policy._state.design_stiffness = 1e7  # stiffer: Bd rises at once
    assert policy._apply(base, force_mode)[0] == pytest.approx(policy.design_damping(1e7))


def test_the_first_contact_sample_bounds_the_stiffness_and_its_design_applies_at_once():
    policy, spec = _policy()
    base, force_mode = np.full(6, 20.0), np.zeros(6)
    n = policy.settings.normal
    v, f, dt = 0.0184, 1.2, spec.simulation.dt
    policy.observe(np.zeros(3), np.zeros(3), np.zeros(6))  # free: the approach
    assert policy._apply(base, np.ones(6))[0] == policy.settings.prior_damping
    policy.observe(-1e-4 * n, -v * n, f * np.concatenate((n, np.zeros(3))))
    # met within the last sample, so at most v dt deep: Km >= f / (v dt)
    assert policy.impact_stiffness == pytest.approx(f / (v * dt), rel=1e-12)
    bd = policy._apply(base, force_mode)[0]
    assert bd == pytest.approx(policy.design_damping(f / (v * dt)))  # not the prior's
    assert bd < policy.settings.prior_damping * 0.5  # at once, not halving per sample
    policy.reset()
    policy.observe(np.zeros(3), np.zeros(3), np.zeros(6))
    policy.observe(np.zeros(3), -1e-4 * n, 1e3 * np.concatenate((n, np.zeros(3))))
    assert policy.impact_stiffness == policy.settings.prior_stiffness  # never above the stiffest


def test_a_sudden_rise_of_the_force_in_contact_raises_the_stiffness_bound():
    from cmffc.control.adaptive import IMPACT_RISE

    policy, spec = _policy()
    n, dt, v = policy.settings.normal, spec.simulation.dt, 0.02

    def wrench(f: float) -> np.ndarray:
        return f * np.concatenate((n, np.zeros(3)))

    policy.observe(np.zeros(3), -v * n, wrench(0.5))  # the first contact: a soft coating
    first = policy.impact_stiffness
    assert first == pytest.approx(0.5 / (v * dt), rel=1e-12)
    fd = policy.settings.desired_force
    policy.observe(-1e-4 * n, -v * n, wrench(0.5 + 0.9 * IMPACT_RISE * fd))  # gradual
    assert policy.impact_stiffness == first
    policy.observe(-2e-4 * n, -v * n, wrench(0.5 + 4.0 * fd))  # the metal below
    rise = 4.0 * fd - 0.9 * IMPACT_RISE * fd
    assert policy.impact_stiffness == pytest.approx(
        min(rise / (v * dt), policy.settings.prior_stiffness)
    )
    assert policy.impact_stiffness > first
    policy.observe(-2e-4 * n, 0.0 * n, wrench(0.5))  # falling force: the bound only rises
    assert policy.impact_stiffness > first


def test_after_a_single_contact_sample_the_object_is_sought_at_the_impact_bound_speed():
    # one sample gives the fit no stiffness (its lower bound, 10 N/m): seeking the object at
    # that object's speed came back to a 1e6 N/m part at the full approach speed
    policy, spec = _policy()
    n, dt, v = policy.settings.normal, spec.simulation.dt, 0.0184
    policy.observe(np.zeros(3), -v * n, 19.5 * np.concatenate((n, np.zeros(3))))
    assert policy.estimator.updates == 1
    assert not policy.estimator.converged
    bound = policy.impact_stiffness
    assert bound == pytest.approx(min(19.5 / (v * dt), policy.settings.prior_stiffness))
    assert policy.reapproach_speed() == pytest.approx(policy._table("speed_table", bound))
    assert policy.reapproach_speed() < 0.2 * policy._table("speed_table", 10.0)


def test_out_of_contact_the_force_mode_seeks_the_object_at_the_safe_speed():
    policy, spec = _policy()
    base = np.full(6, 20.0)
    policy._state.in_contact = False
    bd = policy._apply(base, np.zeros(6))[0]
    fd, kf = spec.controller.desired_force, 1.0
    speed = kf * fd / bd  # Bd X' = Kf (F - Fd) with F = 0
    assert speed == pytest.approx(policy.reapproach_speed())
    assert speed <= spec.approach.speed
    # an impact at that speed on the prior's object stays at 1.2 Fd (the bound is linear in v)
    from cmffc.analysis.contact import physical_peak_bound
    from cmffc.analysis.stability import effective_mass
    from cmffc.scenario.policies import ADAPTIVE_PRIOR

    built = build(spec)
    state = built.robot.state(built.q0, np.zeros(built.robot.n))
    mass = effective_mass(state.jacobian, state.inertia, -built.approach.direction)
    peak = physical_peak_bound(speed, spec.simulation.dt, mass, *ADAPTIVE_PRIOR)
    assert peak == pytest.approx(1.2 * fd, rel=1e-6)


def test_adaptive_tracks_a_soft_coating_onto_the_metal_below_without_losing_contact():
    # 2 mm of 1e3 N/m over 1e5 N/m: 5 N needs the metal. [controller.object_model] says
    # what may lie below, which caps the push so that meeting it stays gentle.
    spec = paper.scenario("cmffc-critical").replace(
        {
            "controller.damping_policy": "adaptive",
            "controller.desired_force": 5.0,
            "controller.contact_threshold": 0.25,
            "simulation.dt": 0.004,
            "simulation.servo_substeps": 4,
            "simulation.duration": 4.0,
            "object.substrate": {"depth": 0.002, "stiffness": 1e5, "damping": 1e3},
            "controller.object_model": {"stiffness": 1e5, "damping": 1e3},
        }
    )
    r = build(spec).run()
    s = r.summary()
    assert s.contact_losses == 0
    assert s.peak_force <= 1.2 * 5.0
    assert s.settling_time <= 1.0
    assert abs(s.steady_state_error) <= 0.02 * 5.0
    # the fit restarted on the metal and found it
    assert r.object_stiffness_estimate[-1] == pytest.approx(1e5, rel=0.1)


def test_a_touch_below_the_contact_threshold_does_not_throw_the_tool_back():
    # Km 1e4 N/m at 4 ms: the first touch reads 2.4 N, below the threshold 5 % of 50 N. The
    # approach holds the prior's Bd, so the compliance model does not drive the tool back
    # (with the paper's Bd = 20 N s/m it went back at 0.12 m/s and bounced off the object)
    spec = paper.scenario("cmffc-critical").replace(
        {
            "controller.damping_policy": "adaptive",
            "object.stiffness": 1e4,
            "object.damping": 100.0,
            "controller.desired_force": 50.0,
            "controller.contact_threshold": 2.5,
            "simulation.dt": 0.004,
            "simulation.servo_substeps": 4,
            "simulation.duration": 2.6,
            "safety.force_limit": 500.0,
            "safety.max_force_reading": 1100.0,
        }
    )
    built = build(spec)
    r = built.run()
    approach = np.asarray(r.mode) == "approach"
    assert 0.0 < r.contact_force[approach].max() < 2.5  # a touch the approach does not see
    prior = adaptive_policy(
        built.scenario, built.robot, built.q0, built.approach
    ).settings.prior_damping
    np.testing.assert_allclose(r.damping[approach, 0], prior, rtol=1e-12)
    s = r.summary()
    assert s.contact_losses == 0
    assert abs(s.steady_state_error) <= 0.02 * 50.0


def test_the_stop_is_short_after_a_first_contact_softer_than_the_servo():
    from cmffc.control.adaptive import STOP_STIFFNESS_RATIO

    policy, spec = _policy()
    dt, v = spec.simulation.dt, 0.0184
    from cmffc.analysis.stability import effective_mass

    built = build(spec)
    state = built.robot.state(built.q0, np.zeros(built.robot.n))
    mass = effective_mass(state.jacobian, state.inertia, -built.approach.direction)
    ks = policy.settings.servo_stiffness
    assert ks == pytest.approx(mass * spec.servo.bandwidth**2, rel=1e-12)  # M ω²
    soft = 0.9 * STOP_STIFFNESS_RATIO * ks * v * dt  # the force whose f/(v dt) is below
    long = policy.settings.long_stop
    assert policy.stop_time(soft, v) == pytest.approx(min(2.0 * dt, long))
    assert policy.stop_time(soft / 0.9 * 1.1, v) == long  # stiffer: the long one
    assert policy.stop_time(soft, 0.0) == long  # no speed: no bound, no guess
    quick = AdaptiveDamping(replace(policy.settings, short_stop=0.005))
    assert quick.stop_time(soft, v) == 0.005


@pytest.mark.parametrize(("km", "short"), [(1e4, True), (1e6, False)])
def test_the_adaptive_stop_time_follows_the_first_contact(km, short):
    # At 4 ms a 20-ms stop goes on v T / 2 = 0.18 mm after the contact is seen: on a part
    # softer than the servo that overtravel makes the first peak. On Km = 1e4 N/m the stop
    # is 2 dt, and the peak is lower than with the 20-ms stop; on Km = 1e6 it is the long
    # stop, 1.5/omega = 30 ms.
    changes = {
        "controller.damping_policy": "adaptive",
        "object.stiffness": km,
        "object.damping": km / 100.0,
        "simulation.dt": 0.004,
        "simulation.servo_substeps": 4,
        "simulation.duration": 2.0,
        "safety.force_limit": 10.0,
        "safety.max_force_reading": 120.0,
    }
    spec = paper.scenario("cmffc-critical").replace(changes)
    built = build(spec)
    r = built.run()
    stop = built.supervisor.transition_time
    assert stop == pytest.approx(0.008 if short else 1.5 / spec.servo.bandwidth)
    if short:
        long = build(spec.replace({"controller.switch_time": 0.02})).run().summary()
        assert r.summary().peak_force < 0.95 * long.peak_force
        assert r.summary().contact_losses == 0


def test_the_long_stop_never_pulls_on_a_tool_that_the_part_holds():
    # the supervisor's stop (a quintic to rest v T/2 further), fed forward to the servo
    # (kp = w^2, kv = 2w), pushes a tool held at the contact with M (a + kv v + kp x): it
    # must stay >= 0 over the whole stop, which needs w T >= 1.24; T = 1/w pulls halfway
    from cmffc.control.supervisor import _quintic_to_rest
    from cmffc.sim.servo import servo_gains

    policy, spec = _policy()
    w = spec.servo.bandwidth
    kp, kv = servo_gains(w)
    v = np.array([0.0184, 0.0, 0.0])

    def least_push(duration: float) -> float:
        pushes = []
        for r in np.linspace(0.0, 1.0, 401):
            x, xd, xdd = _quintic_to_rest(
                np.zeros(3), v, np.zeros(3), 0.5 * duration * v, duration, r
            )
            pushes.append(xdd[0] + kv * xd[0] + kp * x[0])
        return min(pushes)

    assert policy.settings.long_stop == pytest.approx(1.5 / w)
    assert least_push(policy.settings.long_stop) > 0.0
    assert least_push(1.2 / w) < 0.0  # below 1.24/w the stop pulls the tool off
    assert least_push(1.0 / w) < 0.0


def test_a_stiff_part_keeps_contact_after_the_first_impact():
    # 1e6 N/m at 1 N, 4 ms and the paper's 18.4 mm/s, the guard's limit above the 184-N
    # bound (as in the contact benchmark): the part holds the tool at the first contact,
    # and the long stop keeps pushing it on; with a 20-ms stop (w T = 1) the servo's
    # feedforward pulls it off once
    spec = paper.scenario("cmffc-critical").replace(
        {
            "controller.damping_policy": "adaptive",
            "object.stiffness": 1e6,
            "object.damping": 1e4,
            "simulation.dt": 0.004,
            "simulation.servo_substeps": 4,
            "simulation.duration": 2.0,
            "safety.force_limit": 368.0,
            "safety.max_force_reading": 836.0,
        }
    )
    assert build(spec).run().summary().contact_losses == 0
    short = build(spec.replace({"controller.switch_time": 0.02})).run().summary()
    assert short.contact_losses >= 1


def test_a_force_that_rises_and_falls_by_turns_doubles_the_design_stiffness():
    from cmffc.control.adaptive import ALTERNATION_SAMPLES, ALTERNATION_STEP

    policy, _ = _policy()
    n, fd = policy.settings.normal, policy.settings.desired_force
    policy.observe(np.zeros(3), -0.01 * n, 0.5 * fd * np.concatenate((n, np.zeros(3))))
    first = policy.impact_stiffness
    high, low = 1.3 * fd, 0.7 * fd  # a period-2 cycle about Fd, steps above the limit
    for k in range(ALTERNATION_SAMPLES + 1):
        f = high if k % 2 == 0 else low
        policy.observe(np.zeros(3), np.zeros(3), f * np.concatenate((n, np.zeros(3))))
    assert policy.alternation_raises == 1
    assert policy.design_stiffness == pytest.approx(
        min(2.0 * first, policy.settings.prior_stiffness)
    )
    policy.reset()
    small = 0.25 * ALTERNATION_STEP * fd  # a ripple, not a cycle of the loop
    policy.observe(np.zeros(3), -0.01 * n, fd * np.concatenate((n, np.zeros(3))))
    for k in range(3 * ALTERNATION_SAMPLES):
        f = fd + (small if k % 2 == 0 else -small)
        policy.observe(np.zeros(3), np.zeros(3), f * np.concatenate((n, np.zeros(3))))
    assert policy.alternation_raises == 0


def test_a_thin_layer_over_hard_metal_settles_without_a_period_two_cycle():
    # 2 mm of 1e4 N/m over 1e6 N/m at 50 N, 4 ms: the first contact is softer than the
    # servo (a short stop), the fit stays on the layer while the tool presses slowly onto
    # the metal, and its design set off a 23 <-> 63 N cycle there; doubling the design at
    # a period-2 oscillation ends it
    spec = paper.scenario("cmffc-critical").replace(
        {
            "controller.damping_policy": "adaptive",
            "object.stiffness": 1e4,
            "object.damping": 100.0,
            "controller.desired_force": 50.0,
            "object.substrate": {"depth": 0.002, "stiffness": 1e6, "damping": 1e4},
            "controller.object_model": {"stiffness": 1e6, "damping": 1e4},
            "controller.contact_threshold": 2.5,
            "simulation.dt": 0.004,
            "simulation.servo_substeps": 4,
            "simulation.duration": 4.0,
            "safety.force_limit": 500.0,
            "safety.max_force_reading": 1100.0,
        }
    )
    built = build(spec)
    s = built.run().summary()
    assert built.supervisor.transition_time == pytest.approx(0.008)  # type: ignore[attr-defined]
    assert built.supervisor.stop_time is not None  # type: ignore[attr-defined]
    assert s.contact_losses == 0
    assert s.settling_time <= 2.0
    assert abs(s.steady_state_error) <= 0.02 * 50.0


def test_behind_a_filter_the_stop_reads_the_first_sample_as_the_filter_passed_it():
    # a 30-Hz low-pass at 4 ms passes 9 % of a step at its first sample: a 1e6-N/m part
    # must not read as one softer than the servo and get the short stop
    from cmffc.control.input_stage import Compensation

    stage = Compensation(None, None, 30.0, 0.004)
    b0 = stage.first_sample_gain
    step = np.zeros(6)
    step[0] = 10.0
    stage(np.zeros(6), np.eye(3))  # at rest
    assert stage(step, np.eye(3))[0] == pytest.approx(b0 * 10.0, rel=1e-12)
    assert 0.05 < b0 < 0.15
    assert Compensation(None).first_sample_gain == 1.0
    spec = paper.scenario("cmffc-critical").replace(
        {
            "controller.damping_policy": "adaptive",
            "object.stiffness": 1e6,
            "object.damping": 1e4,
            "controller.desired_force": 10.0,
            "controller.contact_threshold": 0.5,
            "simulation.dt": 0.004,
            "simulation.servo_substeps": 4,
            "simulation.duration": 1.8,
            "sensor.filter_cutoff": 30.0,
            "safety.force_limit": 100.0,
            "safety.max_force_reading": 300.0,
        }
    )
    built = build(spec)
    policy = built.controller.controller.policy  # type: ignore[attr-defined]
    assert policy.settings.first_sample_gain == pytest.approx(b0, rel=1e-12)
    built.run()
    stop = built.supervisor.transition_time
    assert stop == pytest.approx(policy.settings.long_stop)  # not the short 2 dt
    assert policy.settings.long_stop > 2.0 * 0.004
