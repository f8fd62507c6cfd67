r"""The contact loop that really runs: a discrete-time analysis, a prediction, a physical bound.

Eq. (18) is the critical damping of a continuous second-order model that ignores the sample
time, the inner servo and the impact. What runs is a sampled loop: every Δt the compliance
model (Eqs. 5/6, exact ZOH) turns the measured force into a held position command, whose
backward differences (Eqs. 9–10) feed the robot's servo, which runs ``servo_substeps``
times per sample against the arm's effective mass m along the object's normal and the
object's spring–damper (Eq. 12). Along the normal, in deviations from the balanced
state, with ξ the tool's penetration and f = K_m ξ + B_m ξ̇ the contact force:

$$
\begin{aligned}
u_k &= -\{S + (1 - S) K_f\}\, f_{k-d}, \qquad X_k = \phi X_{k-1} + \gamma u_k \\
\xi_{c,k} &= X_k,\quad v_{c,k} = (\xi_{c,k} - \xi_{c,k-1})/\Delta t,\quad
a_{c,k} = (v_{c,k} - v_{c,k-1})/\Delta t \\
\ddot\xi &= a_{c,k} + k_v(v_{c,k} - \dot\xi) + k_p(\xi_{c,k} - \xi) - f/m
\quad\text{(held per servo period)}
\end{aligned}
$$

with $\phi = e^{-K_d\Delta t/B_d}$, $\gamma = (1 - \phi)/K_d$, a force that is d
samples old when it is used (`LoopModel.total_sensor_delay`, in servo periods), and a
command that reaches the servo `LoopModel.command_delay` servo periods after it is sent.
The state $z = (\xi, \dot\xi, X_{k-1}, \xi_{c,k-1}, v_{c,k-1}$, the forces a late
sensor has yet to report, the commands on their way$)$ advances by one matrix per
sample, built here column by column from the same equations and integrated exactly; its
eigenvalues say whether the loop is stable and how damped.

The simplest such loop, a behind-a-fast-servo integrator $x_{k+1} = x_k - g\,x_{k-d}$
with loop gain $g = K_m\Delta t/B_d$ and d samples of lag, is stable only for
$g < 2\sin\{\pi/(2(2d+1))\}$ (`delay_gain_limit()`; derived on the docs' "Latency"
page): 2, 1, 0.618 and 0.445 for d = 0 to 3.

The impact itself is not linear (the object pushes, never pulls; the supervisor switches
modes; the guard limits steps), so the predicted peak, overshoot and settling time come from
a reduced-order simulation instead: the scenario's own supervisor, CMFFC controller and
guard, driving a point at the tool with the arm's translational mobility
$(J M^{-1} J^T)_{lin}$ frozen at the contact pose, under the same servo law and rate.

`physical_peak_bound()` is the first-impact force in the worst sampling phase; see its doc.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np
import scipy.linalg

from cmffc.analysis.metrics import Summary, summarise
from cmffc.analysis.stability import effective_mass, spectral_radius
from cmffc.control.cmffc import discretise
from cmffc.control.references import Approach414
from cmffc.control.types import Command, Controller
from cmffc.exceptions import ConfigError
from cmffc.model.robot import Robot
from cmffc.model.spatial import CartesianReference
from cmffc.sim.loop import Settings, run_loop
from cmffc.sim.plant import DelayLine, Measurement, rkg_step
from cmffc.sim.results import SimulationResult
from cmffc.sim.servo import servo_gains
from cmffc.world.surfaces import Surface

__all__ = [
    "Analysis",
    "ArmAtContact",
    "LoopModel",
    "PointContact",
    "analyse_loop",
    "arm_at_contact",
    "damping_ratio",
    "delay_gain_limit",
    "loop_matrix",
    "loop_system",
    "physical_peak_bound",
    "predict",
    "step_response",
]


@dataclass(frozen=True)
class LoopModel:
    """The linearised contact loop along the object's normal (see the module doc).

    Attributes:
        mass: the arm's effective mass along the normal at the contact pose [kg].
        cartesian_inertia: $M_{xi}$ on the force axis at the contact pose [kg] (what
            Eq. 18 uses).
        object_stiffness: $K_m$ [N/m].
        object_damping: $B_m$ [N·s/m].
        stiffness: $K_d$ on the force axis [N/m].
        damping: $B_d$ on the force axis in force mode [N·s/m].
        force_gain: $K_f$ on the force axis.
        dt: controller sample time Δt [s].
        servo_substeps: servo updates per sample.
        servo_bandwidth: ω of the servo [rad/s] (kp = ω², kv = 2ω).
        delay: whole samples between a force measurement and its use (added to
            ``sensor_delay``; what ``cmffc analyse --delay`` adds).
        command_delay: servo periods a command takes to reach the servo.
        sensor_delay: servo periods between a force measurement and its use.
    """

    mass: float
    cartesian_inertia: float
    object_stiffness: float
    object_damping: float
    stiffness: float
    damping: float
    force_gain: float
    dt: float
    servo_substeps: int
    servo_bandwidth: float
    delay: int = 0
    command_delay: int = 0
    sensor_delay: int = 0

    @property
    def total_sensor_delay(self) -> int:
        """The force's age when it is used, in servo periods."""
        return self.delay * self.servo_substeps + self.sensor_delay

    @property
    def lag(self) -> float:
        """The delays in the loop [s]: the sensor's and the command's."""
        return (self.total_sensor_delay + self.command_delay) * self.dt / self.servo_substeps


def _servo_step(model: LoopModel) -> tuple[np.ndarray, np.ndarray]:
    """Exact (ξ, ξ̇) map over one servo period under a held acceleration, with the object."""
    h = model.dt / model.servo_substeps
    aug = np.zeros((3, 3))
    aug[0, 1] = 1.0
    aug[1, 0] = -model.object_stiffness / model.mass
    aug[1, 1] = -model.object_damping / model.mass
    aug[1, 2] = 1.0
    step = scipy.linalg.expm(aug * h)
    return step[:2, :2], step[:2, 2]


def loop_system(model: LoopModel, selection: float = 0.0) -> tuple[np.ndarray, np.ndarray]:
    """The one-sample map ``z' = A z + b·Fd`` of the loop (force mode: ``selection`` 0).

    ``A`` is built column by column from the equations of the module doc; ``b`` is the
    response of the zero state to a unit desired force (which enters through
    $(1 - S) K_f F_d$). The state is (ξ, ξ̇, X, x_c, v_c) of the last sample, then the
    forces a delayed sensor has yet to report, then the commands on their way to the
    servo (each as x_c, v_c, a_c).
    """
    phi_arr, gamma_arr = discretise(
        np.array([model.damping]), np.array([model.stiffness]), model.dt
    )
    phi, gamma = float(phi_arr[0]), float(gamma_arr[0])
    kp, kv = servo_gains(model.servo_bandwidth)
    plant, held = _servo_step(model)
    gain = selection + (1.0 - selection) * model.force_gain
    n = model.servo_substeps
    sensing, sent = model.total_sensor_delay, model.command_delay
    readings = -(-sensing // n)  # forces kept: the one used is this many samples old
    capture = (n - sensing % n) % n  # the substep whose force it is
    commands = -(-sent // n)  # commands kept: the oldest the servo may still be using
    size = 5 + readings + 3 * commands

    def advance(z: np.ndarray, desired: float) -> np.ndarray:
        xi, xid, x_prev, c_prev, vc_prev = z[:5]
        forces = z[5 : 5 + readings]
        queue = z[5 + readings :].reshape(commands, 3)
        force = model.object_stiffness * xi + model.object_damping * xid
        used = force if readings == 0 else forces[-1]
        x = phi * x_prev + gamma * (-gain * used + (1.0 - selection) * model.force_gain * desired)
        vc = (x - c_prev) / model.dt
        ac = (vc - vc_prev) / model.dt
        y = np.array([xi, xid])
        captured = force
        for i in range(n):
            if i == capture and i > 0:
                captured = model.object_stiffness * y[0] + model.object_damping * y[1]
            back = -((i - sent) // n)  # 0: this sample's command; k: k samples old
            xc, vcc, acc = (x, vc, ac) if back == 0 else queue[back - 1]
            accel = acc + kv * (vcc - y[1]) + kp * (xc - y[0])
            y = plant @ y + held * accel
        history = [captured, *forces[:-1]] if readings else []
        sent_queue = [x, vc, ac, *queue[:-1].ravel()] if commands else []
        return np.array([y[0], y[1], x, x, vc, *history, *sent_queue])

    matrix = np.column_stack([advance(e, 0.0) for e in np.eye(size)])
    return matrix, advance(np.zeros(size), 1.0)


def loop_matrix(model: LoopModel, selection: float = 0.0) -> np.ndarray:
    """The one-sample state matrix ``A`` of `loop_system()`."""
    return loop_system(model, selection)[0]


def step_response(model: LoopModel, samples: int) -> np.ndarray:
    """The linear loop's contact force [N] per sample after a unit desired force from rest.

    The contact is taken as bilateral (the object may pull): a measure of the loop's own
    damping, not of the impact (that is `predict()`'s).
    """
    matrix, b = loop_system(model)
    z = np.zeros(matrix.shape[0])
    out = np.empty(samples)
    for k in range(samples):
        out[k] = model.object_stiffness * z[0] + model.object_damping * z[1]
        z = matrix @ z + b
    return out


def delay_gain_limit(delay: int) -> float:
    r"""The largest stable gain g of $x_{k+1} = x_k - g\,x_{k-d}$ with d samples of lag.

    Its characteristic polynomial $z^{d+1} - z^d + g$ first puts a root on the unit
    circle, $z = e^{j\theta}$, where $g = |e^{j\theta} - 1| = 2\sin(\theta/2)$ and the
    phase condition $(d + 1/2)\theta = \pi/2$ holds, so

    $$ g_{max} = 2\sin\frac{\pi}{2(2d+1)}. $$

    CMFFC behind a fast, stiff servo on a soft object is this loop with
    $g = K_m\Delta t/B_d$ (for $K_d\Delta t \ll B_d$): a delay caps the gain, and so
    sets the smallest damping $B_d > K_m\Delta t/g_{max}$.

    Args:
        delay: samples of lag d, ≥ 0.
    """
    if not (isinstance(delay, int) and delay >= 0):
        raise ConfigError(f"delay = {delay!r} samples; it must be a whole number >= 0")
    return 2.0 * math.sin(math.pi / (2 * (2 * delay + 1)))


def damping_ratio(eigenvalue: complex) -> float:
    """ζ of a discrete pole: −ln|λ| / √(ln²|λ| + arg²λ); 1 for a positive real pole."""
    radius, angle = abs(eigenvalue), abs(np.angle(eigenvalue))
    if radius == 0.0:
        return 1.0
    if angle < 1e-9:
        return 1.0 if radius < 1.0 else -1.0
    decay = -math.log(radius)
    return decay / math.hypot(decay, angle)


def physical_peak_bound(
    speed: float, dt: float, mass: float, stiffness: float, damping: float, delay: float = 0.0
) -> float:
    r"""The first-impact force [N] a controller sampled at Δt meets in the worst phase.

    A sampled controller learns of the contact at the first sample after it, and the
    command it then computes acts from that sample on. In the worst phase the tool meets
    the object just after a sample, and nothing can change for a whole Δt. Until then the
    tool keeps about the approach speed ``v`` (a servo that tracks the approach pushes on),
    or moves as the free mass m meeting the spring–damper. So the force the object reaches
    within Δt of contact is that of the free impact,

    $$
    m\ddot\delta + B_m\dot\delta + K_m\delta = 0,\quad \delta(0) = 0,\
    \dot\delta(0) = v,
    $$

    taken at its largest over [0, Δt]. A soft object gives about $K_m v\Delta t + B_m v$,
    a stiff one about $v\sqrt{K_m m}$ for a light damper. With a lag in the loop (a sensor
    that reports late, a command that reaches the servo late) nothing changes for
    Δt + lag, and the window is that long.

    It is a reference for the worst sampling phase, not a strict lower bound. A luckier
    phase, or a servo that brakes the tool harder than the object does, can come in under
    it. The peaks seen at the controller's samples can too, since a stiff impact passes
    between two samples. Only a slower approach or faster sampling lower it for every
    phase.

    Args:
        speed: approach speed v [m/s] at contact.
        dt: controller sample time Δt [s].
        mass: the arm's effective mass along the normal [kg].
        stiffness: $K_m$ [N/m].
        damping: $B_m$ [N·s/m].
        delay: the loop's lag [s], ≥ 0: the sensor's and the command's delays.
    """
    a = np.array([[0.0, 1.0], [-stiffness / mass, -damping / mass]])
    samples = 201
    # the free impact at 201 instants over the window: one exact step exp(A h) applied
    # again and again (one matrix exponential instead of 201)
    step = scipy.linalg.expm(a * ((dt + delay) / (samples - 1)))
    states = np.empty((samples, 2))
    state = np.array([0.0, speed])
    for k in range(samples):
        states[k] = state
        state = step @ state
    force = stiffness * states[:, 0] + damping * states[:, 1]
    return float(np.max(np.maximum(force, 0.0)))


@dataclass(frozen=True)
class Analysis:
    """The verdict on a scenario's contact loop (see the module doc).

    Attributes:
        stable: the force-mode loop's spectral radius is below 1.
        spectral_radius: largest eigenvalue magnitude of the force-mode loop per sample.
        damping_ratio: the damping ratio of its dominant eigenvalue (1 for real poles).
        eigenvalues: all eigenvalues of the force-mode loop.
        compliance_radius: the spectral radius of the compliance-mode loop (S = 1).
        predicted: the reduced-order run's metrics (peak, overshoot, settling, ...).
        physical_bound: `physical_peak_bound()` at the scenario's approach [N].
        model: the loop's parameters.
    """

    stable: bool
    spectral_radius: float
    damping_ratio: float
    eigenvalues: np.ndarray
    compliance_radius: float
    predicted: Summary
    physical_bound: float
    model: LoopModel

    def as_dict(self) -> dict[str, Any]:
        """The JSON of ``cmffc analyse --json``: exactly these keys."""
        p = self.predicted
        return {
            "stable": self.stable,
            "spectral_radius": self.spectral_radius,
            "damping_ratio": self.damping_ratio,
            "predicted": {
                "peak_force": p.peak_force,
                "overshoot_percent": p.overshoot_percent,
                "settling_time": p.settling_time,
            },
        }


@dataclass(frozen=True)
class ArmAtContact:
    """The arm where the tool touches the object along the approach.

    Attributes:
        q: the joint angles there [rad], (n,).
        mass: the arm's effective mass along the object's normal [kg].
        cartesian_inertia: the diagonal of $M_x$ there [kg; kg·m²], (6,) (what
            Eq. 18 uses).
        mobility: the translational mobility $(J M^{-1} J^T)_{lin}$ [1/kg], 3×3.
    """

    q: np.ndarray
    mass: float
    cartesian_inertia: np.ndarray
    mobility: np.ndarray


def arm_at_contact(
    robot: Robot, q0: np.ndarray, approach: Approach414, surface: Surface
) -> ArmAtContact:
    """The arm at the contact pose: closed-loop inverse kinematics along the approach.

    Args:
        robot: the arm.
        q0: the start pose [rad].
        approach: the approach (its start, direction and rotation are used).
        surface: the object (its first contact's point and normal are used).
    """
    q = q0.copy()
    distance = float(surface.normal @ (approach.start - surface.point))
    for travel in np.linspace(0.0, distance, 20):
        target = approach.start + travel * approach.direction
        for _ in range(3):
            q = robot.ik_step(q, target, approach.rotation)
    state = robot.state(q, np.zeros(robot.n))
    linear = state.jacobian[:3]
    mobility = linear @ np.linalg.solve(state.inertia, linear.T)
    mass = effective_mass(state.jacobian, state.inertia, surface.normal)
    return ArmAtContact(q, mass, state.cartesian_inertia_diagonal.copy(), mobility)


class PointContact:
    """The reduced model of the contact (see the module doc): a point at the tool.

    It is a different model from the arm, not a shortcut of it: the arm's translational
    mobility is frozen at the contact pose, the orientation is ignored, and the object
    pushes along its first contact's normal. The servo law is the robot's (Eq. 8 on a
    point: a = a_c + kv (v_c − v) + kp (x_c − x)) at the same rate, with the same command
    and sensor delays (``settings``), and the loop that drives it is the simulator's
    (`cmffc.sim.loop.run_loop()`).

    Args:
        surface: the object.
        approach: the approach (the point starts at its start, at rest).
        mobility: the arm's translational mobility at the contact pose [1/kg], 3×3.
        servo_bandwidth: ω of the servo [rad/s] (kp = ω², kv = 2ω).
        settings: the timing.
        joints: the length of the (zero) joint vectors of the samples.
    """

    def __init__(
        self,
        surface: Surface,
        approach: Approach414,
        mobility: np.ndarray,
        servo_bandwidth: float,
        settings: Settings,
        joints: int = 6,
    ) -> None:
        self.surface, self.mobility, self.joints = surface, mobility, joints
        self.kp, self.kv = servo_gains(servo_bandwidth)
        self.y = np.concatenate((approach.start, np.zeros(3)))
        self._rotation = approach.rotation
        self.substeps, self.integration_substeps = (
            settings.servo_substeps,
            settings.integration_substeps,
        )
        self.h = settings.dt / settings.servo_substeps / settings.integration_substeps
        self._zero = np.zeros(joints)
        self._tick = 0
        self._commands: DelayLine[CartesianReference] | None = None
        if settings.command_delay_steps:
            zero = np.zeros(6)
            still = CartesianReference(approach.start.copy(), approach.rotation, zero, zero)
            self._commands = DelayLine(settings.command_delay_steps, still)
        self._sensed: DelayLine[tuple[np.ndarray, np.ndarray]] | None = None
        if settings.sensor_delay_steps:
            self._sensed = DelayLine(settings.sensor_delay_steps, self._view())

    def _view(self) -> tuple[np.ndarray, np.ndarray]:
        y = self.y
        pose = np.eye(4)
        pose[:3, :3] = self._rotation
        pose[:3, 3] = y[:3]
        return self.surface.wrench(y[:3], y[3:]), pose

    def measure(self) -> Measurement:
        """The point's wrench and pose (the joint vectors are zero)."""
        wrench, pose = self._view()
        sensed = None if self._sensed is None else self._sensed.at(self._tick)
        return Measurement(self._zero, self._zero, wrench, pose, None, sensed)

    def hold(self, command: Command, t: float) -> None:
        """One sample of the Cartesian command under the point servo.

        Raises:
            ConfigError: the command is not a Cartesian one.
        """
        sent = command.cartesian
        if sent is None:
            raise ConfigError("predict: the controller sent no Cartesian command")
        if self._commands is not None:
            self._commands.send(self._tick, sent)
        y, kp, kv = self.y, self.kp, self.kv
        for _ in range(self.substeps):
            ref = sent if self._commands is None else self._commands.at(self._tick)
            accel = (
                ref.acceleration[:3] + kv * (ref.velocity[:3] - y[3:]) + kp * (ref.position - y[:3])
            )

            def derivative(z: np.ndarray, a: np.ndarray = accel) -> np.ndarray:
                return self._derivative(z, a)

            for _ in range(self.integration_substeps):
                y = rkg_step(derivative, y, self.h)
            self._tick += 1
            if self._sensed is not None:
                self.y = y
                self._sensed.send(self._tick, self._view())
        self.y = y

    def _derivative(self, z: np.ndarray, accel: np.ndarray) -> np.ndarray:
        force = self.surface.normal_force(z[:3], z[3:]) * self.surface.normal
        return np.concatenate((z[3:], accel + self.mobility @ force))


def predict(
    controller: Controller,
    surface: Surface,
    approach: Approach414,
    mobility: np.ndarray,
    settings: Settings,
    servo_bandwidth: float,
    *,
    joints: int = 6,
    name: str = "reduced",
) -> SimulationResult:
    """The reduced-order run: a controller on `PointContact`.

    Args:
        controller: a fresh Cartesian position controller (its damping policy should take
            Mx frozen at the contact pose).
        surface: the object.
        approach: the approach (the point starts at its start, at rest).
        mobility: the arm's translational mobility at the contact pose [1/kg], 3×3.
        settings: the timing.
        servo_bandwidth: ω of the servo [rad/s] (kp = ω², kv = 2ω).
        joints: the length of the (zero) joint vectors of the samples.
        name: the result's name.

    Raises:
        ConfigError: the controller sent no Cartesian command.
    """
    point = PointContact(surface, approach, mobility, servo_bandwidth, settings, joints)
    return run_loop(point, controller, settings, surface.normal, name=name)


def analyse_loop(
    model: LoopModel, predicted: SimulationResult, approach_speed: float, desired_force: float
) -> Analysis:
    """The verdict on a contact loop: its eigenvalues, and the reduced run's metrics.

    Args:
        model: the loop.
        predicted: the reduced-order run (`predict()`) of the same controller.
        approach_speed: the approach speed at contact [m/s] (for the physical bound).
        desired_force: the force the prediction is judged against [N].
    """
    matrix = loop_matrix(model, selection=0.0)
    eigenvalues = np.linalg.eigvals(matrix)
    radius = spectral_radius(matrix)
    dominant = eigenvalues[int(np.argmax(np.abs(eigenvalues)))]
    bound = physical_peak_bound(
        approach_speed,
        model.dt,
        model.mass,
        model.object_stiffness,
        model.object_damping,
        model.lag,
    )
    return Analysis(
        stable=bool(radius < 1.0),
        spectral_radius=radius,
        damping_ratio=damping_ratio(complex(dominant)),
        eigenvalues=eigenvalues,
        compliance_radius=spectral_radius(loop_matrix(model, selection=1.0)),
        predicted=summarise(predicted, desired_force),
        physical_bound=bound,
        model=model,
    )
