r"""The tuner: the fastest well-damped CMFFC gains for an object, and an approach speed.

`tune()` takes the design of `cmffc.analysis.design.design()` for the scenario's
contact loop (the sampled loop that really runs, not the continuous model of Eq. 18), then
the fastest approach speed whose predicted run (the reduced-order run of
`cmffc.scenario.contact.predict()`) keeps its first peak below ``max_peak``, never loses
contact and settles: a scan down a log grid between max(0.1 m/s, the scenario's speed)
and 0.5 mm/s, refined by bisection (`_fastest`). The predicted run lasts until
`PREDICTED_AFTER_CONTACT` after the switch to force mode, and the scenario written runs
as long. Both switches to force mode (``controller.switch_transfer``) are tried and the
one that allows the faster approach is kept, the scenario's own on a tie: the paper's
switch (``"none"``) moves the command by about F/Kd at the switch, which relieves the
force with a stiff Kd and loses the contact with a soft one (Kd = 100 N/m at 0.8 N:
8 mm). The loop model holds the scenario's delays (``simulation.command_delay``,
``sensor.delay``), so the design and the speed are for the lag the robot has.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from cmffc.analysis.design import Design, design
from cmffc.analysis.metrics import Summary, summarise
from cmffc.control.references import Approach414
from cmffc.exceptions import ConfigError
from cmffc.scenario.build import Built, build
from cmffc.scenario.contact import loop_model, predict
from cmffc.scenario.policies import with_design
from cmffc.scenario.schema import Scenario
from cmffc.scenario.shapes import MeshSpec

__all__ = ["PEAK_MARGIN", "PREDICTED_AFTER_CONTACT", "Tuning", "tune", "tuned_scenario"]

_SLOWEST, _FASTEST = 0.0005, 0.1  # m/s
_SCAN = 13  # speeds scanned from the fastest down: 1.7 apart between 0.1 m/s and 0.5 mm/s


@dataclass(frozen=True)
class Tuning:
    """A tuned scenario: the design, the approach speed, the switch and the predicted response."""

    design: Design
    approach_speed: float
    predicted: Summary
    scenario: Scenario
    switch_transfer: str = "offset"

    def as_dict(self) -> dict[str, Any]:
        """The JSON of ``cmffc tune --json``."""
        d, p = self.design, self.predicted
        return {
            "damping": d.damping,
            "stiffness": d.stiffness,
            "force_gain": d.force_gain,
            "approach_speed": self.approach_speed,
            "switch_transfer": self.switch_transfer,
            "spectral_radius": d.spectral_radius,
            "bandwidth": d.bandwidth,
            "predicted": {
                "peak_force": p.peak_force,
                "overshoot_percent": p.overshoot_percent,
                "settling_time": p.settling_time,
                "contact_losses": p.contact_losses,
            },
        }


def _contact_time(spec: Scenario, speed: float) -> float:
    ramp = spec.approach.ramp_time
    approach = Approach414(np.eye(4), [1.0, 0.0, 0.0], speed, ramp)
    if isinstance(spec.object, MeshSpec):
        raise ConfigError(
            "cmffc tune: the object is a mesh part (object.shape = 'mesh'); tune the contact "
            "on a plane of its material (object.shape = 'plane' with its stiffness and "
            "damping) and use the gains on the part"
        )
    return approach.time_to_travel(spec.object.distance)


def tuned_scenario(
    spec: Scenario,
    gains: Design,
    speed: float | None = None,
    switch: str | None = None,
    after: float = 3.0,
) -> Scenario:
    """``spec`` with the design on its force axis (constant damping) and, if given, a speed.

    With a speed the run is made long enough for ``after`` seconds after contact (at
    least the scenario's duration). ``switch`` sets ``controller.switch_transfer`` (None:
    the scenario's).
    """
    changes: dict[str, Any] = {}
    if switch is not None:
        changes["controller.switch_transfer"] = switch
    if speed is not None:
        changes["approach.speed"] = speed
        contact = _contact_time(spec, speed)
        changes["simulation.duration"] = max(
            spec.simulation.duration, math.ceil((contact + after) * 10.0) / 10.0
        )
    return with_design(spec, gains, changes)


#: The tuner keeps its predicted peak this far (relative) below ``max_peak``, so that the
#: full run keeps it too: the reduced-order prediction is within 0.1 % of the simulated peak
#: on the paper's press (benchmarks/contact_validation.py).
PEAK_MARGIN = 0.01

#: How long after the switch to force mode the tuner's predicted run goes on [s]; the
#: scenario it writes (`tuned_scenario`) runs as long, so the settling is inside both.
PREDICTED_AFTER_CONTACT = 3.0


#: The longest the predicted run goes on after contact [s], however slowly the force creeps.
MAX_AFTER_CONTACT = 60.0


def _peak(spec: Scenario, folder: Path, speed: float) -> tuple[Summary, float]:
    """The reduced-order run's metrics at ``speed``, and how long it ran after contact [s].

    It runs until `PREDICTED_AFTER_CONTACT` after the switch to force mode. A slow
    approach through a soft Kd creeps in compliance mode (about Kd·v newtons per second)
    before the force reaches the switch, so the run is lengthened from the creep it shows,
    up to `MAX_AFTER_CONTACT`.
    """
    contact = _contact_time(spec, speed)
    fd = spec.controller.desired_force
    after = PREDICTED_AFTER_CONTACT
    for _ in range(4):
        trial = spec.replace({"approach.speed": speed, "simulation.duration": contact + after})
        built = build(trial, folder)
        _, mx, mobility = loop_model(built, 0)
        result = predict(built, mx, mobility)
        end = float(result.t[-1])
        switched = np.flatnonzero(result.mode == "force")
        if switched.size:
            needed = float(result.t[switched[0]]) - contact + PREDICTED_AFTER_CONTACT
        else:  # still creeping: extrapolate the last second's rise to the switch
            force, t = result.contact_force, result.t
            recent = t >= end - 1.0
            slope = float(np.polyfit(t[recent], force[recent], 1)[0]) if recent.sum() > 2 else 0.0
            if not slope > 0.0:
                break  # the force does not rise: it never switches (not settled)
            to_switch = (spec.controller.switch_ratio * fd - float(force[-1])) / slope
            needed = end - contact + max(to_switch, 0.0) * 1.2 + PREDICTED_AFTER_CONTACT
        if needed <= after + 1e-9 or after >= MAX_AFTER_CONTACT:
            break
        after = min(math.ceil(needed * 10.0) / 10.0, MAX_AFTER_CONTACT)
    return summarise(result, fd), after


def tune(built: Built, max_peak: float | None = None, folder: Path | None = None) -> Tuning:
    """Tune a built Cartesian CMFFC scenario: gains by the design, then the speed.

    Args:
        built: the scenario (its object is taken as known: the true one).
        max_peak: largest predicted first peak [N]; default 1.2 × the desired force.
            The predicted run must also keep contact (no bounce) and settle at the speed
            chosen, and its peak stays `PEAK_MARGIN` below max_peak.
        folder: where the scenario's relative paths resolve (default: the built's).

    Raises:
        ConfigError: an adaptive scenario, no design, or no speed down to 0.5 mm/s keeps
            the peak below max_peak, the contact and settles, with either switch.
    """
    folder = built.folder if folder is None else folder
    c = built.scenario.controller
    if c.damping_policy == "adaptive":
        raise ConfigError(
            "tune: damping_policy = 'adaptive' designs itself from its online estimate; tune "
            "a scenario with a constant or critical damping and [controller.object_model], "
            "or run the adaptive one as it is"
        )
    fd = c.desired_force
    limit = 1.2 * fd if max_peak is None else float(max_peak)
    if not (math.isfinite(limit) and limit > fd):
        raise ConfigError(f"--max-peak {max_peak!r} N; it must exceed the desired force {fd} N")
    model, _, _ = loop_model(built, 0)
    gains = design(model)

    def keeps(summary: Summary) -> bool:  # the promise: the peak, no bounce, and it settles
        return (
            summary.peak_force <= (1.0 - PEAK_MARGIN) * limit
            and summary.contact_losses == 0
            and math.isfinite(summary.settling_time)
        )

    own = c.switch_transfer
    found: list[tuple[float, Summary, float, str]] = []
    failed: list[str] = []
    for switch in (own, "offset" if own == "none" else "none"):
        result = _fastest(tuned_scenario(built.scenario, gains, switch=switch), folder,
                          max(_FASTEST, built.approach.speed), keeps)  # fmt: skip
        if isinstance(result, str):
            failed.append(f"switch_transfer = {switch!r}: {result}")
        else:
            speed, (summary, after) = result
            found.append((speed, summary, after, switch))
    if not found:
        raise ConfigError(
            f"tune: at no approach speed from {_SLOWEST * 1e3:g} mm/s up does the predicted "
            f"run keep --max-peak {limit:g} N, keep contact and settle within "
            f"{PREDICTED_AFTER_CONTACT:g} s of the switch ({'; '.join(failed)})"
        )
    # the faster approach wins; on a tie the scenario's own switch (listed first)
    speed, best, after, chosen = max(found, key=lambda f: f[0] * (1.0 + 1e-9 * (f[3] == own)))
    written = tuned_scenario(built.scenario, gains, speed, chosen, after)
    return Tuning(gains, speed, best, written, chosen)


def _fastest(
    spec: Scenario, folder: Path, high: float, keeps: Callable[[Summary], bool]
) -> tuple[float, tuple[Summary, float]] | str:
    """The fastest speed whose predicted run ``keeps`` the promise, its run and its length.

    Whether a speed keeps it need not be monotone in the speed: with the paper's switch
    a slow approach can reach the switch at a low force and lose the contact there while
    a faster one keeps it. So the speeds are scanned from ``high`` down to `_SLOWEST` on
    a log grid (`_SCAN` steps), and the first that keeps it is refined by bisection
    towards the faster neighbour, to 1 % in speed. A string says why none keeps it.
    """
    faster = None
    last = None
    for speed in np.geomspace(high, _SLOWEST, _SCAN):
        run = _peak(spec, folder, float(speed))
        last = run[0]
        if keeps(run[0]):
            if faster is None:
                return float(speed), run
            low, best, up = float(speed), run, faster
            while up / low > 1.01:
                middle = math.sqrt(low * up)
                trial = _peak(spec, folder, middle)
                if keeps(trial[0]):
                    low, best = middle, trial
                else:
                    up = middle
            return low, best
        faster = float(speed)
    assert last is not None
    return (
        f"at {_SLOWEST * 1e3:g} mm/s peak {last.peak_force:.4g} N, {last.contact_losses} "
        f"contact losses, settling {last.settling_time:.3g} s"
    )
