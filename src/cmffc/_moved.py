"""The module paths of cmffc's flat layout, kept working: each old name warns once.

Until the layers became subpackages, cmffc's modules sat side by side (``cmffc.robots``,
``cmffc.sensor``, ``cmffc.simulate``, ...). Importing `cmffc` registers each old
module path as a light stand-in whose names resolve, on first use, to the object in its
new home, with a `FutureWarning` (once per name) that says where that is. Nothing
is imported before a name is used, and the object is the same one (``isinstance`` and
pickling see one class).
"""

from __future__ import annotations

import importlib
import sys
import types
import warnings
from importlib.machinery import ModuleSpec
from typing import Any

__all__ = ["MOVED", "install", "moved_module"]


def _same(module: str, names: str) -> dict[str, str]:
    """Every name of ``names`` (space-separated) lives in ``module`` under the same name."""
    return dict.fromkeys(names.split(), module)


#: old module -> {old name: new home}, the new home ``"module"`` (same name) or
#: ``"module:name"`` (renamed).
MOVED: dict[str, dict[str, str]] = {
    "cmffc.contact": {
        **_same(
            "cmffc.analysis.contact",
            "Analysis LoopModel damping_ratio loop_matrix loop_system physical_peak_bound "
            "step_response",
        ),
        **_same("cmffc.scenario.contact", "analyse loop_model predict"),
    },
    "cmffc.contact_benchmark": _same(
        "cmffc.studies.contact_benchmark", "BD_GRID ROWS cells guard_limit report run verdict"
    ),
    "cmffc.environment": {
        **_same("cmffc.world.surfaces", "Cylinder Plane Sphere Surface"),
        **_same("cmffc.world.heightfield", "HeightField load_heightfield"),
    },
    "cmffc.paper": _same(
        "cmffc.scenario.cases", "CASES POLISHING SHIPPED cases run scenario scenario_text"
    ),
    "cmffc.path": _same("cmffc.control.paths", "CirclePath LinePath Path WaypointPath raster"),
    "cmffc.plotting": _same(
        "cmffc.analysis.plotting",
        "paper_figures plot_damping plot_force plot_path plot_result plot_stability_map "
        "plot_sweep plot_tool_fit save_figure",
    ),
    "cmffc.report": _same("cmffc.studies.report", "Claim claims reproduce variants"),
    "cmffc.results": _same("cmffc.sim.results", "AXES SimulationResult"),
    "cmffc.robot": _same(
        "cmffc.model.robot",
        "JointFriction Robot RobotState cartesian_inertia_from singularity_measure",
    ),
    "cmffc.robots": _same("cmffc.model.robots", "DHLink build_dh_model dh_friction puma560"),
    "cmffc.robots.dh": _same("cmffc.model.robots.dh", "DHLink build_dh_model dh_friction"),
    "cmffc.robots.named": _same("cmffc.model.robots.named", "ARMS NamedArm named_robot urdf_path"),
    "cmffc.robots.puma560": _same(
        "cmffc.model.robots.puma560", "PUMA560_LINKS QN QR QS QZ puma560"
    ),
    "cmffc.rsi": _same(
        "cmffc.drivers.rsi",
        "Element RobotPacket RsiConfig abc_to_rotation load_config parse_config "
        "parse_robot_packet rotation_to_abc",
    ),
    "cmffc.rsi.cli": _same("cmffc.cli.rsi", "add_parsers"),
    "cmffc.rsi.client": _same(
        "cmffc.drivers.rsi.client", "ClientReport ClientSettings RsiClient RsiCycle"
    ),
    "cmffc.rsi.config": _same(
        "cmffc.drivers.rsi.config", "Element RsiConfig load_config parse_config"
    ),
    "cmffc.rsi.emulator": _same(
        "cmffc.drivers.rsi.emulator", "EmulatorReport EmulatorSettings RobotEmulator"
    ),
    "cmffc.rsi.force": _same(
        "cmffc.drivers.rsi.force", "CompensatedForce ForceSource TagForce UdpForce"
    ),
    "cmffc.rsi.netft": _same(
        "cmffc.drivers.netft",
        "COMMAND_BIAS COMMAND_START COMMAND_STOP RDT_PORT NetFtEmulator NetFtForce "
        "pack_record request unpack_record",
    ),
    "cmffc.rsi.protocol": _same(
        "cmffc.drivers.rsi.protocol",
        "MAX_PACKET_BYTES PacketError ResponseWriter RobotPacket abc_to_rotation "
        "parse_robot_packet rotation_to_abc",
    ),
    "cmffc.rsi.record": _same("cmffc.drivers.rsi.record", "Hold StaticRecorder"),
    "cmffc.rsi.session": _same(
        "cmffc.drivers.rsi.session",
        "CorrectionLimits ResponseTimes apply_correction check_cycle correction_between "
        "parse_address",
    ),
    "cmffc.rsi.targets": _same(
        "cmffc.drivers.targets", "LineTargets Target TargetSource UdpTargets parse_target"
    ),
    # what every driver shares sits beside drivers/cycle.py, not inside drivers/rsi/
    "cmffc.drivers.rsi.targets": _same(
        "cmffc.drivers.targets", "LineTargets Target TargetSource UdpTargets parse_target"
    ),
    "cmffc.sensor": {
        **_same("cmffc.world.sensor", "GRAVITY Mount SimulatedSensor ToolLoad"),
        **_same("cmffc.control.input_stage", "Compensation InputStage"),
        **_same("cmffc.sim.sensing", "SensorPipeline"),
        **_same(
            "cmffc.studies.identify",
            "LOG_COLUMNS ToolFit identify_tool read_static_log write_static_log",
        ),
    },
    "cmffc.servo": _same(
        "cmffc.sim.servo", "ComputedTorque ResolvedAcceleration ServoType make_servo servo_gains"
    ),
    "cmffc.simulate": {
        **_same("cmffc.sim.loop", "Settings simulate"),
        **_same("cmffc.sim.plant", "MAX_JOINT_SPEED Plant Servo rkg_step"),
        "Controller": "cmffc.control.types",
        "Sensor": "cmffc.sim.loop:SensorModel",
    },
    "cmffc.spatial": _same(
        "cmffc.model.spatial",
        "CartesianReference CommandDifferences JointReference axis_rotation cartesian_error "
        "minimal_rotation",
    ),
    "cmffc.stability": _same(
        "cmffc.analysis.stability", "AxisLoop effective_mass rkg_substeps_needed spectral_radius"
    ),
    "cmffc.state": _same(
        "cmffc.model.state", "RobotState cartesian_inertia_from singularity_measure"
    ),
    "cmffc.sweep": _same(
        "cmffc.studies.sweep",
        "METRICS PATH_METRICS Run SweepSpec dask_executor expand init_worker load_spec run",
    ),
    "cmffc.trajectory": _same("cmffc.control.references", "Approach414 CartesianReference Hold"),
    "cmffc.tuning": {
        **_same("cmffc.studies.tuning", "Tuning tune tuned_scenario"),
        **_same(
            "cmffc.analysis.design",
            "MAX_STATIC_ERROR Design design fastest_damping responsive static_error well_damped",
        ),
        **_same("cmffc.scenario.policies", "ADAPTIVE_PEAK ADAPTIVE_PRIOR adaptive_policy"),
    },
}


class _MovedModule(types.ModuleType):
    """A stand-in for an old module: its names resolve to their new home, with a warning."""

    def __init__(self, name: str, names: dict[str, str]) -> None:
        super().__init__(name, f"Moved: the names of {name} now live elsewhere (see cmffc._moved).")
        self.__spec__ = ModuleSpec(name, None, is_package=True)
        self.__path__: list[str] = []
        self.__all__ = sorted(names)
        self._homes = names

    def __getattr__(self, name: str) -> Any:
        home = self._homes.get(name)
        if home is None:  # a name first, as in the old package (puma560 is a function)
            submodule = sys.modules.get(f"{self.__name__}.{name}")
            if isinstance(submodule, _MovedModule):
                return submodule
            raise AttributeError(f"module {self.__name__!r} has no attribute {name!r}")
        module, _, new_name = home.partition(":")
        value = getattr(importlib.import_module(module), new_name or name)
        warnings.warn(
            f"{self.__name__}.{name} has moved to {module}.{new_name or name}; import it "
            "from there (the old path will be removed)",
            FutureWarning,
            stacklevel=2,
        )
        setattr(self, name, value)  # once per name: the next use finds it without a warning
        return value

    def __dir__(self) -> list[str]:
        return sorted(self._homes)


def moved_module(name: str) -> types.ModuleType | None:
    """The stand-in registered for the old module ``name``, or None."""
    module = sys.modules.get(name)
    return module if isinstance(module, _MovedModule) else None


def install() -> None:
    """Register a stand-in for each old module path that no longer exists."""
    for name, names in MOVED.items():
        if name not in sys.modules:
            sys.modules[name] = _MovedModule(name, names)
