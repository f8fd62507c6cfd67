"""The external system's side of RSI: a controller driving a robot.

Each cycle: the robot's packet arrives; the newest waiting packet is taken (older ones
are superseded, never answered; a duplicate or an older IPOC than one already answered is
ignored); the controller turns the joint angles and the force reading into a command; the
command becomes an RSI correction within the client's own per-cycle and total limits; the
answer goes back with the packet's IPOC — unless the cycle's deadline has passed, in which
case the answer is dropped, never sent stale.

`RsiCycle` is that cycle as a pure function of the packet's bytes (no socket, no clock),
on the cycle every interface shares (`cmffc.drivers.cycle.RobotCycle`); `RsiClient` is
the shared UDP transport (`cmffc.drivers.udp.UdpSession`: one robot per session, other
senders counted and never answered, the garbage collector frozen). The cycle knows the
controller, the robot model and the start pose, never a scenario.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import cast

import numpy as np

from cmffc.control.types import Controller, TargetTaking
from cmffc.drivers.cycle import CycleSettings, RobotCycle, SessionReport, TargetFeed
from cmffc.drivers.rsi.config import RsiConfig
from cmffc.drivers.rsi.force import ForceSource
from cmffc.drivers.rsi.protocol import PacketError, ResponseWriter, parse_robot_packet
from cmffc.drivers.udp import UdpSession
from cmffc.exceptions import ConfigError
from cmffc.model.robot import Robot

__all__ = ["ClientReport", "ClientSettings", "RsiClient", "RsiCycle"]

#: Packets after which the robot's real cycle (its smallest IPOC step) must match --cycle.
CYCLE_CHECK_PACKETS = 5

#: How an RSI session runs (`cmffc.drivers.cycle.CycleSettings`; mode "absolute" or
#: "relative").
ClientSettings = CycleSettings

#: What happened in an RSI session (`cmffc.drivers.cycle.SessionReport`).
ClientReport = SessionReport


class RsiCycle(RobotCycle):
    """One RSI cycle as a function: the robot's packet in, the answer out; see the module doc.

    Args:
        controller: a controller with Cartesian (``RKorr``) or joint (``AKorr``) output.
        robot: the robot model (its joint angles are AIPos in radians).
        q0: the start pose [rad]; the robot must be within ``start_tolerance_deg`` of it.
        config: the robot's RSI Ethernet configuration.
        settings: cycle, mode (``"absolute"`` or ``"relative"``), limits.
        force: where the force reading comes from.
        normal: the outward normal (base frame) to log the contact force along, read at
            each cycle; None logs the force magnitude.
        targets: a stream of runtime targets (`cmffc.drivers.targets`); None: no
            stream.
        target_sink: what takes the targets (``Built.target_sink``); required with
            ``targets``.
    """

    def __init__(
        self,
        controller: Controller,
        robot: Robot,
        q0: np.ndarray,
        config: RsiConfig,
        settings: CycleSettings,
        force: ForceSource,
        normal: Callable[[], np.ndarray] | None = None,
        targets: TargetFeed | None = None,
        target_sink: TargetTaking | None = None,
    ) -> None:
        if settings.mode not in ("absolute", "relative"):
            raise ConfigError(f"--mode {settings.mode!r}; use 'absolute' or 'relative'")
        if config.only_send:
            raise ConfigError(f"{config.source}: ONLYSEND is TRUE; the robot takes no corrections")
        config.require_send("AIPos", "the joint angles (DEF_AIPos)")
        self.writer = ResponseWriter(config)
        wanted = "cartesian" if self.writer.kind == "cartesian" else "joint"
        if controller.output != wanted:
            raise ConfigError(
                f"a {self.writer.kind} correction ({self.writer.correction}) needs a controller "
                f"with {wanted} output (scenario controller.type = "
                f"{'cmffc' if wanted == 'cartesian' else 'cmffc-joint'!r}); this one has "
                f"{controller.output} output"
            )
        self.config, self.force = config, force
        super().__init__(
            controller, robot, q0, settings, self.writer.kind, normal, targets, target_sink
        )

    def new_report(self) -> SessionReport:
        """Start a session: an empty report with preallocated logs."""
        self._ipoc0, self._last_ipoc = 0, -1
        self._packets, self._smallest_step = 0, math.inf
        return super().new_report()

    def __call__(self, data: bytes) -> bytes | None:
        """The answer to one packet, or None if it is not to be answered."""
        report = self.report
        try:
            packet = parse_robot_packet(data, self.config)
            q = packet.axes("AIPos")
        except (PacketError, KeyError):
            report.malformed += 1
            return None
        if q.shape != (self.n,):
            report.malformed += 1
            return None
        if self.started and packet.ipoc <= self._last_ipoc:
            report.out_of_order += 1  # a duplicate or a reordered older packet: not answered
            return None
        if self.started:
            self._check_cycle(packet.ipoc - self._last_ipoc)
        self._last_ipoc = packet.ipoc
        if not self.started:
            self.start(q)
            self._ipoc0 = packet.ipoc
        t = (packet.ipoc - self._ipoc0) / 1000.0
        measured = packet.pose() if "RIst" in packet.values else None
        wrench = self.force.read(packet, self.start_pose if measured is None else measured)
        absolute = self.step(t, q, measured, wrench)
        # RSI sums relative corrections component by component, so the increment is the
        # difference of the absolute corrections, angles included.
        relative = self.settings.mode == "relative"
        return self.writer.answer(absolute - self.previous if relative else absolute, packet.ipoc)

    def _check_cycle(self, step_ms: int) -> None:
        """Refuse a robot whose IPOC steps say it runs at another cycle than ``--cycle``."""
        cycle_ms = round(self.settings.cycle * 1000)
        self._packets += 1
        self._smallest_step = min(self._smallest_step, step_ms)
        wrong = step_ms % cycle_ms != 0 or (
            self._packets >= CYCLE_CHECK_PACKETS and self._smallest_step != cycle_ms
        )
        if wrong:
            raise ConfigError(
                f"the robot's IPOC advances by {self._smallest_step:g} ms per packet, but the "
                f"client runs at --cycle {cycle_ms} ms: give --cycle {self._smallest_step:g} "
                "(the robot program's #IPO or #IPO_FAST)"
            )


class RsiClient(UdpSession):
    """Serves a robot over UDP with an `RsiCycle` (`cmffc.drivers.udp.UdpSession`).

    Args:
        cycle: the cycle logic (controller, robot, configuration, settings, force source).
        listen: (host, port) to listen on.
        on_ready: called once the socket is bound (e.g. to tell a waiting peer).
        robot: the robot's (IP address, port or None); None: the first sender of a
            well-formed packet (`cmffc.drivers.udp.parse_robot_address`).
    """

    def __init__(
        self,
        cycle: RsiCycle,
        listen: tuple[str, int],
        on_ready: Callable[[], None] | None = None,
        *,
        robot: tuple[str, int | None] | None = None,
    ) -> None:
        super().__init__(cycle, listen, on_ready, robot=robot, name="RSI")
        self.kind, self.writer = cycle.kind, cycle.writer

    def run(self) -> SessionReport:
        """Serve the robot until it stops sending; returns the session's report."""
        return cast(SessionReport, super().run())
