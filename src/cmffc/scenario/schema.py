"""The scenario schema: every key of a scenario file, its type, unit, default and range.

Validated by pydantic in strict mode when a file is loaded: unknown keys, wrong types,
missing values and out-of-range numbers are refused with the file and the key path in
the message. `Scenario.replace()` changes keys in code and validates again;
`json_schema()` is the JSON Schema that editors use to complete and check keys.
"""

from __future__ import annotations

import tomllib
from collections.abc import Mapping
from pathlib import Path
from typing import Annotated, Any, Literal, get_args, get_origin

from pydantic import BaseModel, Field, ValidationError, field_validator, model_validator

from cmffc.exceptions import ConfigError
from cmffc.scenario.shapes import (
    PLANNED,
    VARIANTS,
    Finite,
    NonNegative,
    ObjectSpec,
    PathSpec,
    Positive,
    Strict,
    key,
)

__all__ = [
    "ApproachSpec",
    "ControllerSpec",
    "ObjectModelSpec",
    "ObjectSpec",
    "PathSpec",
    "ProcessSpec",
    "RobotSpec",
    "SafetySpec",
    "Scenario",
    "ServoSpec",
    "SimulationSpec",
    "json_schema",
    "load",
    "loads",
]

PerAxis = Positive | Annotated[list[Positive], Field(min_length=6, max_length=6)]


class RobotSpec(Strict):
    """The arm and its start pose."""

    model: str = key(
        '"puma560", a named arm of example-robot-data ("ur5", "panda"; extra cmffc[robots]), '
        "or a URDF file (relative to the scenario file)",
        default="puma560",
    )
    tool_frame: str | None = key(
        "the URDF frame carrying the tool (URDF models only)", default=None
    )
    friction: bool = key("add the toolbox's joint friction (puma560 only)", default=False)
    q0_deg: Annotated[list[Finite], Field(min_length=1)] | None = key(
        "start joint angles, one per joint, within the joint limits (a named arm's own "
        "start pose if omitted)",
        "deg",
        default=None,
    )
    locked_joints: list[str] = key(
        "URDF joints held at zero and removed from the model (a gripper's fingers)",
        default=[],
    )


class ApproachSpec(Strict):
    """The 4-1-4 approach of section 4.1: a quartic speed-up, then constant speed."""

    speed: Positive = key("final approach speed", "m/s")
    ramp_time: Positive = key("time to reach the speed from standstill", "s")


class ObjectModelSpec(Strict):
    """What the controller believes of the object (for the critical and tuned damping)."""

    stiffness: Positive = key("the believed stiffness Km", "N/m")
    damping: NonNegative = key("the believed viscosity Bm", "N·s/m")


class ControllerSpec(Strict):
    """The force controller, its damping policy and the supervisor's thresholds.

    The force-mode selection matrix is given either as ``force_axes`` (the axes under
    force control) or as ``selection``, its diagonal of 0 (force) and 1 (compliance).
    """

    type: Literal["cmffc", "cmffc-joint", "hcc"] = key(
        "cmffc (Cartesian, Eq. 6), cmffc-joint (joint space, Eq. 7) or hcc (torque, Eq. 11)"
    )
    damping_policy: Literal["constant", "critical", "tuned", "adaptive"] = key(
        "constant Bd; the pose-following critical damping of Eq. 18 (Eq. 15 for hcc); "
        "tuned: the gains of cmffc tune for the sampled loop; adaptive: Bd re-tuned from "
        "an online estimate of the object, never reading [object] (tuned and adaptive: "
        "cmffc only)",
        default="constant",
    )
    object_model: ObjectModelSpec | None = key(
        "the object the critical and tuned damping assume (default: the true [object]); "
        "adaptive's prior and the stiffest object it expects (default prior Km 1e6 N/m, "
        "Bm 1e4 N·s/m; given, it also caps the push into the object)",
        default=None,
    )
    desired_force: Positive = key("desired contact force Fd, pressing on the object", "N")
    stiffness: PerAxis = key(
        "desired stiffness Kd: one value or six (x, y, z, rx, ry, rz of task_frame)", "N/m; N·m/rad"
    )
    damping: PerAxis = key("desired damping Bd: one value or six", "N·s/m; N·m·s/rad")
    force_gain: PerAxis = key("force feedback gain Kf: one value or six", "1")
    force_axes: Annotated[list[Annotated[int, Field(ge=0, le=5)]], Field(min_length=1)] = key(
        "axes under force control (0..5 = x, y, z, rx, ry, rz) of task_frame, no repeats",
        default=[0],
    )
    task_frame: Literal["base", "object"] = key(
        "the frame of force_axes, S, Kd, Bd and Kf: base, or object (z along the approach, "
        "into the surface; x along the path, or base x, on the surface)",
        default="base",
    )
    selection: Annotated[list[Literal[0, 1]], Field(min_length=6, max_length=6)] | None = key(
        "the force-mode diagonal of S instead of force_axes: 0 force, 1 compliance",
        default=None,
    )
    contact_threshold: Positive = key(
        "force that counts as contact; below desired_force", "N", default=0.05
    )
    switch_ratio: Annotated[float, Field(gt=0, le=1)] = key(
        "fraction of desired_force that ends the compliance mode", default=0.8
    )
    switch_time: NonNegative | Literal["auto"] = key(
        'duration of the bumpless compliance → force switch; "auto" chooses it',
        "s",
        default="auto",
    )
    switch_transfer: Literal["offset", "none"] = key(
        "offset: the switch starts from the command and takes the compliance offset X "
        "over on the force axes (bumpless at any Fd); none: the paper's, X is kept and "
        "x_d starts from the approach (the force drops at the switch when Fd is large)",
        default="offset",
    )
    damping_floor: Positive = key(
        "smallest critical damping used (raised and counted)", "N·s/m", default=1.0
    )

    @field_validator("force_axes")
    @classmethod
    def _unique(cls, v: list[int]) -> list[int]:
        if len(set(v)) != len(v):
            raise ValueError(f"force_axes {v} names an axis twice")
        return v

    @model_validator(mode="after")
    def _selection_agrees(self) -> ControllerSpec:
        if self.contact_threshold >= self.desired_force:
            raise ValueError(
                f"contact_threshold = {self.contact_threshold} N must be below desired_force = "
                f"{self.desired_force} N"
            )
        if self.selection is None:
            return self
        axes = [i for i, s in enumerate(self.selection) if s == 0]
        if not axes:
            raise ValueError("selection has no 0: no axis would be under force control")
        if "force_axes" in self.model_fields_set and axes != self.force_axes:
            raise ValueError(f"selection {self.selection} and force_axes {self.force_axes} differ")
        return self.model_copy(update={"force_axes": axes})


class ServoSpec(Strict):
    """The robot's own position servo: critically damped, kp = ω², kv = 2ω."""

    type: Literal["resolved-acceleration", "computed-torque"] = key(
        "resolved-acceleration (Eq. 8, for cmffc) or computed-torque (for cmffc-joint)",
        default="resolved-acceleration",
    )
    bandwidth: Positive = key("servo bandwidth ω", "rad/s")


class SafetySpec(Strict):
    """The safety guard (`cmffc.control.safety`) around a Cartesian CMFFC controller."""

    enabled: bool = key("guard the controller (type cmffc only)", default=True)
    force_limit: Positive | None = key(
        "contact force that makes the tool back off; default 10 × desired_force",
        "N",
        default=None,
    )
    max_speed: Positive = key(
        "largest command speed (ISO 10218's reduced speed)", "m/s", default=0.25
    )
    max_rotation_speed: Positive = key("largest command rotation speed", "rad/s", default=1.0)
    backoff_speed: Positive = key("speed of the back-off above force_limit", "m/s", default=0.01)
    max_force_reading: Positive = key(
        "largest plausible sensor reading (a typical F/T range)", "N", default=500.0
    )


class SensorSpec(Strict):
    """The force/torque sensor between flange and tool (`cmffc.world.sensor`).

    The simulated sensor reads, in its frame, the contact wrench plus the tool's weight, a
    bias and noise; the controller's input stage takes them off again (as far as it is
    told to) and filters. Without this section the controller reads the true wrench.
    """

    mount_offset: Annotated[list[Finite], Field(min_length=3, max_length=3)] = key(
        "the sensor's origin in the tool frame (e.g. [0, 0, -0.12]: 0.12 m above the tool point)",
        "m",
        default=[0.0, 0.0, 0.0],
    )
    mount_abc_deg: Annotated[list[Finite], Field(min_length=3, max_length=3)] = key(
        "the sensor's axes in the tool frame as KUKA's A, B, C, R = Rz(A) Ry(B) Rx(C)",
        "deg",
        default=[0.0, 0.0, 0.0],
    )

    tool_mass: NonNegative = key("mass of the tool below the sensor", "kg", default=0.0)
    tool_center_of_mass: Annotated[list[Finite], Field(min_length=3, max_length=3)] = key(
        "the tool's centre of mass in the sensor frame", "m", default=[0.0, 0.0, 0.0]
    )
    bias: Annotated[list[Finite], Field(min_length=6, max_length=6)] = key(
        "the sensor's offset (force; moment)", "N; N·m", default=[0.0] * 6
    )
    noise: NonNegative = key("RMS noise on each force axis", "N", default=0.0)
    torque_noise: NonNegative = key("RMS noise on each moment axis", "N·m", default=0.0)
    seed: Annotated[int, Field(ge=0)] = key("seed of the noise", default=0)
    gravity_compensation: bool = key(
        "the controller subtracts the tool's weight for the current pose (tool_mass, "
        "tool_center_of_mass as declared here, or as found by cmffc identify-tool)",
        default=True,
    )
    tare_samples: Annotated[int, Field(ge=0)] = key(
        "readings at the start pose averaged to measure the bias before the approach "
        "(the controller reads zero meanwhile); 0: no taring, the bias stays in",
        default=10,
    )
    filter_cutoff: Positive | None = key(
        "cutoff of the controller's low-pass filter (2nd-order Butterworth); none: no filter",
        "Hz",
        default=None,
    )
    delay: Annotated[float, Field(ge=0, le=1.0, allow_inf_nan=False)] = key(
        "how old a reading is when the controller gets it (a fieldbus or UDP sensor's lag), "
        "rounded to the servo period simulation.dt / simulation.servo_substeps",
        "s",
        default=0.0,
    )


class SimulationSpec(Strict):
    """Timing: see `cmffc.sim.loop.Settings`."""

    duration: Positive = key("simulated time", "s", default=5.0)
    dt: Positive = key("controller sampling time Δt", "s", default=0.01)
    servo_substeps: Annotated[int, Field(ge=1)] = key(
        "servo updates per controller sample", default=10
    )
    integration_substeps: Annotated[int, Field(ge=1)] = key(
        "Runge–Kutta–Gill steps per servo update", default=1
    )
    command_delay: Annotated[float, Field(ge=0, le=1.0, allow_inf_nan=False)] = key(
        "how long a position command takes to reach the servo (a robot interface's lag), "
        "rounded to the servo period dt / servo_substeps",
        "s",
        default=0.0,
    )
    plant: Literal["pinocchio", "mujoco"] = key(
        "the physics: cmffc's own (Pinocchio, Eq. 12, Runge–Kutta–Gill) or MuJoCo's "
        "(cmffc[mujoco])",
        default="pinocchio",
    )
    mujoco_substeps: Annotated[int, Field(ge=1)] = key(
        "MuJoCo steps per servo update (plant = 'mujoco')", default=10
    )
    mujoco_mesh: Literal["patch", "hfield"] = key(
        "how a mesh part is given to MuJoCo (plant = 'mujoco'): 'patch', a box on the "
        "smooth surface's tangent plane under the tool, moved each servo period; "
        "'hfield', the part resampled as a height field, whose force spikes where the "
        "tool crosses its triangles' edges",
        default="patch",
    )


Poisson = Annotated[float, Field(ge=0, lt=0.5, allow_inf_nan=False)]


class ProcessSpec(Strict):
    """The removal process: Preston's law, the tool's contact and its motion.

    Absent, no removal is computed. See `cmffc.analysis.removal`.
    """

    preston: Positive = key(
        "Preston's coefficient k_p: removal rate per pressure and speed", "m²/N"
    )
    pad: Literal["flat", "ball"] = key(
        '"flat": uniform pressure over a disc of pad_radius; "ball": Hertz contact of a '
        "ball of ball_radius (with the moduli)",
        default="flat",
    )
    pad_radius: Positive | None = key("the flat pad's radius (pad = 'flat')", "m", default=None)
    ball_radius: Positive | None = key("the ball's radius (pad = 'ball')", "m", default=None)
    pad_modulus: Positive | None = key(
        "the ball's Young's modulus (pad = 'ball')", "Pa", default=None
    )
    part_modulus: Positive | None = key(
        "the part's Young's modulus (pad = 'ball')", "Pa", default=None
    )
    pad_poisson: Poisson = key("the ball's Poisson's ratio (pad = 'ball')", default=0.45)
    part_poisson: Poisson = key("the part's Poisson's ratio (pad = 'ball')", default=0.3)
    spindle_speed: NonNegative = key("the tool's spin about its axis", "rpm", default=0.0)
    orbit_eccentricity: NonNegative = key("a random-orbit tool's orbit radius", "m", default=0.0)
    orbit_speed: NonNegative = key(
        "the orbit's speed (with orbit_eccentricity)", "rpm", default=0.0
    )
    target_depth: Positive | None = key("the depth the job should remove", "m", default=None)
    resolution: Positive | None = key(
        "the grid's spacing on a part other than a mesh (a mesh's vertices are its sites); "
        "default: a quarter of the contact radius at the desired force",
        "m",
        default=None,
    )
    contact_threshold: NonNegative | None = key(
        "samples with a contact force above this remove material; default: "
        "controller.contact_threshold",
        "N",
        default=None,
    )

    @model_validator(mode="after")
    def _pad_keys(self) -> ProcessSpec:
        need = (
            ("pad_radius",)
            if self.pad == "flat"
            else ("ball_radius", "pad_modulus", "part_modulus")
        )
        other = (
            ("ball_radius", "pad_modulus", "part_modulus")
            if self.pad == "flat"
            else ("pad_radius",)
        )
        for name in need:
            if getattr(self, name) is None:
                raise ValueError(f"process.{name}: required with process.pad = {self.pad!r}")
        for name in other:
            if getattr(self, name) is not None:
                raise ValueError(
                    f"process.{name} = {getattr(self, name)!r} does not apply to "
                    f"process.pad = {self.pad!r}; remove it"
                )
        if (self.orbit_eccentricity > 0) != (self.orbit_speed > 0):
            raise ValueError(
                f"process.orbit_eccentricity = {self.orbit_eccentricity:g} m and "
                f"process.orbit_speed = {self.orbit_speed:g} rpm: an orbit needs both > 0 "
                "(or both 0: no orbit)"
            )
        return self

    def effective_modulus(self) -> float:
        """The ball contact's E* [Pa]: 1/E* = (1 − ν₁²)/E₁ + (1 − ν₂²)/E₂ (0 for a flat pad)."""
        if self.pad_modulus is None or self.part_modulus is None:
            return 0.0
        return 1.0 / (
            (1.0 - self.pad_poisson**2) / self.pad_modulus
            + (1.0 - self.part_poisson**2) / self.part_modulus
        )


#: The contact threshold must be at least this many times the force noise's RMS: the
#: noise then crosses it at a sample with probability 3e-7 (one-sided, Gaussian), about
#: once in 4 hours at 4 ms.
NOISE_THRESHOLD_RATIO = 5.0


class Scenario(Strict):
    """A whole scenario file."""

    name: str | None = key("output name; default: the scenario file's name", default=None)
    description: str = key("free text", default="")
    robot: RobotSpec
    object: ObjectSpec
    approach: ApproachSpec
    controller: ControllerSpec
    servo: ServoSpec | None = key("required by cmffc and cmffc-joint, refused by hcc", default=None)
    safety: SafetySpec | None = key("the guard's settings; default: on for cmffc", default=None)
    sensor: SensorSpec | None = key(
        "the F/T sensor and the controller's input stage; default: the true wrench", default=None
    )
    path: PathSpec | None = key(
        "a stroke along the surface once the force has settled; default: press in place",
        default=None,
    )
    simulation: SimulationSpec = SimulationSpec()
    process: ProcessSpec | None = key(
        "the removal process (Preston's law); default: no removal computed", default=None
    )

    @model_validator(mode="after")
    def _planned_on_a_mesh(self) -> Scenario:
        if self.path is not None and self.path.shape in PLANNED and self.object.shape != "mesh":
            raise ValueError(
                f"path.shape = {self.path.shape!r} is planned on a mesh part; it needs "
                f"object.shape = 'mesh', not {self.object.shape!r}"
            )
        return self

    @model_validator(mode="after")
    def _threshold_above_noise(self) -> Scenario:
        # a threshold within the noise is crossed in free air: the approach stops before
        # the part (a 0.05-N threshold with 0.05-N noise: 20 contact losses at Km = 1e5)
        noise = self.sensor.noise if self.sensor is not None else 0.0
        floor = NOISE_THRESHOLD_RATIO * noise
        if self.controller.contact_threshold < floor:
            raise ValueError(
                f"controller.contact_threshold = {self.controller.contact_threshold:g} N is "
                f"below {NOISE_THRESHOLD_RATIO:g} x sensor.noise = {floor:g} N: the noise alone "
                f"crosses it in free air and the approach stops before the part; set it to "
                f"at least {floor:g} N"
            )
        return self

    def replace(self, changes: Mapping[str, Any], source: str = "replace()") -> Scenario:
        """A new, validated scenario with dotted keys changed.

        ``spec.replace({"object.stiffness": 1e5, "servo.bandwidth": 80.0})``. A key that
        is not in the schema, or a value it does not allow, is a `ConfigError`
        naming the key; ``self`` is never changed. A value of None removes the key, as if
        the file did not give it (``{"path": None}``: no path). A new ``object.shape`` or
        ``path.shape`` drops the old shape's keys that the new one has no use for (a
        line's ``length`` for a circle), unless ``changes`` sets them too.
        """
        data = self.model_dump(exclude_none=True)
        for dotted, value in changes.items():
            set_dotted(data, dotted, value, source)
        for section, variants in VARIANTS.items():
            shape = changes.get(f"{section}.shape")
            node = data.get(section)
            if shape in variants and isinstance(node, dict):
                wanted = variants[shape].model_fields
                given = {k.split(".", 1)[1] for k in changes if k.startswith(f"{section}.")}
                for stale in [k for k in node if k not in wanted and k not in given]:
                    del node[stale]
        return validate(data, source)


def _sections(annotation: Any) -> list[type[BaseModel]]:
    """The section classes a field may hold: one, or the variants of a union."""
    out: list[type[BaseModel]] = []
    for arg in get_args(annotation) or (annotation,):
        if get_origin(arg) is Annotated:
            out += _sections(get_args(arg)[0])
        elif isinstance(arg, type) and issubclass(arg, BaseModel):
            out.append(arg)
        elif get_args(arg):
            out += _sections(arg)
    return out


def set_dotted(data: dict[str, Any], dotted: str, value: Any, source: str) -> None:
    """Set ``data[a][b] = value`` for ``dotted = "a.b"``, checking the key exists in the schema.

    A key of a section with variants (the object's and the path's ``shape``) exists if
    one of the variants has it; whether it fits the shape is the validation's to say.
    """
    parts = dotted.split(".")
    models: list[type[BaseModel]] = [Scenario]
    node = data
    for depth, part in enumerate(parts):
        known = [m for m in models if part in m.model_fields]
        if not known:
            where = ".".join(parts[:depth]) or "the top level"
            keys = sorted({name for m in models for name in m.model_fields})
            raise ConfigError(
                f"{source}: unknown scenario key {dotted!r}: {where} has no {part!r}; "
                f"its keys are {', '.join(keys)}"
            )
        if depth == len(parts) - 1:
            if value is None:
                node.pop(part, None)  # as if the file did not give it
            else:
                node[part] = value
            return
        models = [m for k in known for m in _sections(k.model_fields[part].annotation)]
        if not models:
            raise ConfigError(
                f"{source}: scenario key {dotted!r}: {part!r} is a value, not a section"
            )
        node = node.setdefault(part, {})


def _section_at(loc: tuple[Any, ...]) -> type[BaseModel]:
    """The section class at a validation error's location (a variant by its tag)."""
    model: type[BaseModel] = Scenario
    for part in loc:
        if part in model.model_fields:
            sections = _sections(model.model_fields[part].annotation)
            model = sections[0] if sections else model
        else:  # a variant's tag
            tagged = (v for vs in VARIANTS.values() for tag, v in vs.items() if tag == part)
            model = next(tagged, model)
    return model


def _error(err: Any) -> str:
    """One validation error as ``key: message (got value)``, the variant tag left out."""
    loc = [str(p) for p in err["loc"]]
    variant = ""
    if len(loc) >= 2 and loc[0] in VARIANTS and loc[1] in VARIANTS[loc[0]]:
        variant = f" of {loc[0]}.shape = {loc[1]!r}"
        loc = [loc[0], *loc[2:]]
    key = ".".join(loc)
    if not key:  # a check across sections: its message names the keys
        return str(err["msg"]).removeprefix("Value error, ")
    if err["type"] == "union_tag_invalid":
        tags = ", ".join(VARIANTS.get(key, {})) or err["ctx"]["expected_tags"]
        return f"{key}.shape = {err['ctx']['tag']!r} is not a shape; use one of {tags}"
    if err["type"] == "value_error":  # a check of the section's own: the message names keys
        return str(err["msg"]).removeprefix("Value error, ")
    if err["type"] == "extra_forbidden":
        keys = ", ".join(_section_at(err["loc"][:-1]).model_fields)
        return f"{key}: unknown key{variant} (got {err.get('input')!r}); the keys are {keys}"
    if err["type"] == "missing" and variant:
        return f"{key}: required{variant}"
    return f"{key}: {err['msg']}{variant} (got {err.get('input')!r})"


def _format_error(e: ValidationError, source: str) -> str:
    return f"{source}: " + "; ".join(_error(err) for err in e.errors())


def validate(data: Mapping[str, Any], source: str = "<scenario>") -> Scenario:
    """Validate a scenario given as nested mappings; errors name ``source`` and the key path."""
    try:
        return Scenario.model_validate(data)
    except ValidationError as e:
        raise ConfigError(_format_error(e, source)) from e


def loads(text: str, source: str = "<scenario>") -> Scenario:
    """Parse and validate scenario TOML text; errors name ``source`` and the key path."""
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as e:
        raise ConfigError(f"{source}: not valid TOML: {e}") from e
    return validate(data, source)


def load(path: str | Path) -> tuple[Scenario, Path]:
    """Read and validate a scenario file; returns it with its folder (for relative paths).

    A scenario without a ``name`` takes the file's name (without ``.toml``).
    """
    path = Path(path)
    try:
        text = path.read_text()
    except OSError as e:
        raise ConfigError(f"cannot read scenario file {str(path)!r}: {e.strerror}") from e
    spec = loads(text, str(path))
    if spec.name is None:
        spec = spec.model_copy(update={"name": path.stem})
    return spec, path.parent


def json_schema() -> dict[str, Any]:
    """The JSON Schema of a scenario file (draft 2020-12), for editors and other tools."""
    schema = Scenario.model_json_schema()
    schema["$schema"] = "https://json-schema.org/draft/2020-12/schema"
    schema["title"] = "cmffc scenario"
    return schema
