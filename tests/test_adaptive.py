"""The adaptive policy: the object estimator, and damping that never reads the true object."""

from __future__ import annotations

import numpy as np
import pytest

from cmffc import ConfigError, paper
from cmffc.control.adaptive import ObjectEstimator
from cmffc.scenario import build
from cmffc.tuning import adaptive_policy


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
        ObjectEstimator(forgetting=1.5)


def test_the_adaptive_policy_does_not_depend_on_the_true_object():
    spec = paper.scenario("cmffc-critical").replace({"controller.damping_policy": "adaptive"})
    a, b = (build(spec.replace({"object.stiffness": km})) for km in (1e3, 1e5))
    pa = adaptive_policy(a.scenario, a.robot, a.approach)
    pb = adaptive_policy(b.scenario, b.robot, b.approach)
    np.testing.assert_array_equal(pa.damping_table, pb.damping_table)
    assert pa.prior_damping == pb.prior_damping


@pytest.mark.parametrize("km", [1e3, 1e4])
def test_adaptive_estimates_the_object_and_settles(km):
    spec = paper.scenario("cmffc-critical").replace({
        "controller.damping_policy": "adaptive", "object.stiffness": km,
        "object.damping": km / 100})  # fmt: skip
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
