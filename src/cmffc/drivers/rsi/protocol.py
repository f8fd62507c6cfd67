"""RSI datagrams: the robot's ``<Rob>`` packet in, the external system's ``<Sen>`` answer out.

Robot packets are untrusted input: a packet over `MAX_PACKET_BYTES`, with a DTD or
entities (refused as defusedxml refuses them), nested deeper than RSI's two levels, without an
integer ``IPOC`` or with a value that is not a finite number is rejected with
`PacketError`, never a crash. Poses are converted at this edge only: RSI speaks mm
and degrees with KUKA's A, B, C angles ($R = R_z(A) R_y(B) R_x(C)$), cmffc speaks
m and radians.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from xml.parsers import expat

import defusedxml.ElementTree as SafeET  # type: ignore[import-untyped]
import numpy as np

from cmffc.drivers.rsi.config import RsiConfig
from cmffc.exceptions import CmffcError
from cmffc.model.spatial import abc_to_rotation, rotation_to_abc

__all__ = [
    "MAX_PACKET_BYTES",
    "PacketError",
    "ResponseWriter",
    "RobotPacket",
    "abc_to_rotation",
    "parse_robot_packet",
    "rotation_to_abc",
]

#: Largest robot packet accepted [bytes]; RSI packets are a few hundred bytes.
MAX_PACKET_BYTES = 8192


class PacketError(CmffcError, ValueError):
    """A datagram that is not a well-formed, plausible RSI packet."""


@dataclass(frozen=True)
class RobotPacket:
    """One robot packet.

    Attributes:
        ipoc: the robot's timestamp, to be echoed.
        values: numeric attributes by element, in the configuration's attribute order.
    """

    ipoc: int
    values: dict[str, tuple[float, ...]]

    def pose(self, name: str = "RIst") -> np.ndarray:
        """A Cartesian pose element as a 4×4 transform [m]."""
        x, y, z, a, b, c = self.values[name]
        pose = np.eye(4)
        pose[:3, :3] = abc_to_rotation(a, b, c)
        pose[:3, 3] = (x * 1e-3, y * 1e-3, z * 1e-3)
        return pose

    def axes(self, name: str = "AIPos") -> np.ndarray:
        """An axis element as joint angles [rad]."""
        return np.radians(self.values[name])


def _root(data: bytes, tag: str, what: str):  # type: ignore[no-untyped-def]
    """The root element of a datagram, checked for size, safety and its name."""
    if len(data) > MAX_PACKET_BYTES:
        raise PacketError(f"{what} of {len(data)} bytes (at most {MAX_PACKET_BYTES})")
    try:
        root = SafeET.fromstring(data, forbid_dtd=True)
    except Exception as e:  # expat and defusedxml raise several unrelated types
        raise PacketError(f"not acceptable XML: {type(e).__name__}: {e}") from e
    if root.tag != tag:
        raise PacketError(f"root element <{root.tag}>, expected <{tag}>")
    return root


class _Reader:
    """One ``<Rob>`` packet read with expat's callbacks: no tree, no DTD, two levels."""

    def __init__(self, config: RsiConfig) -> None:
        self.config = config
        self.depth = 0
        self.values: dict[str, tuple[float, ...]] = {}
        self.ipoc_text: list[str] | None = None
        self.text: list[str] | None = None  # the character data of a value element
        self.name = ""

    def start(self, name: str, attrs: dict[str, str]) -> None:
        self.depth += 1
        if self.depth == 1:
            if name != "Rob":
                raise PacketError(f"root element <{name}>, expected <Rob>")
            return
        if self.depth > 2:
            raise PacketError(f"<{self.name}> has children; RSI packets are two levels deep")
        self.name = name
        if name == "IPOC":
            self.ipoc_text = []
            self.text = self.ipoc_text
            return
        layout = self.config.send.get(name)
        if layout is None or layout.type in ("STRING", "BOOL"):
            self.text = None
            return
        if layout.attributes:
            self.text = None
            try:  # map, not a generator: this runs for every element of every packet
                numbers = tuple(map(float, map(attrs.__getitem__, layout.attributes)))
            except (KeyError, ValueError) as e:
                raise PacketError(f"<{name}> lacks a number: {e}") from e
            self._store(name, numbers)
        else:
            self.text = []

    def end(self, name: str) -> None:
        if self.depth == 2 and self.text is not None and name != "IPOC":
            try:
                number = float("".join(self.text))
            except ValueError as e:
                raise PacketError(f"<{name}> lacks a number: {e}") from e
            self._store(name, (number,))
        if self.depth == 2:
            self.text = None
        self.depth -= 1

    def chars(self, data: str) -> None:
        if self.text is not None:
            self.text.append(data)

    def _store(self, name: str, numbers: tuple[float, ...]) -> None:
        if not all(map(math.isfinite, numbers)):
            raise PacketError(f"<{name}> holds a non-finite number")
        self.values[name] = numbers


def _refuse_dtd(*args: object) -> int:
    raise PacketError("not acceptable XML: a DTD or an entity declaration (untrusted input)")


def parse_robot_packet(data: bytes, config: RsiConfig) -> RobotPacket:
    """Parse and check a ``<Rob>`` datagram against the configuration's ``SEND`` layout.

    It runs once per cycle, so it reads the packet with expat's callbacks rather than
    building a tree (16 µs instead of defusedxml's 180 µs here), with defusedxml's
    protections for this two-level format: no DTD, no entity declarations, no external
    entities (an undefined entity is an XML error), at most `MAX_PACKET_BYTES`.

    Raises:
        PacketError: the datagram is not an acceptable robot packet (see module doc).
    """
    if len(data) > MAX_PACKET_BYTES:
        raise PacketError(f"packet of {len(data)} bytes (at most {MAX_PACKET_BYTES})")
    reader = _Reader(config)
    parser = expat.ParserCreate()
    parser.SetParamEntityParsing(expat.XML_PARAM_ENTITY_PARSING_NEVER)
    parser.StartDoctypeDeclHandler = _refuse_dtd
    parser.EntityDeclHandler = _refuse_dtd
    parser.UnparsedEntityDeclHandler = _refuse_dtd
    parser.ExternalEntityRefHandler = _refuse_dtd
    parser.StartElementHandler = reader.start
    parser.EndElementHandler = reader.end
    parser.CharacterDataHandler = reader.chars
    try:
        parser.Parse(data, True)
    except expat.ExpatError as e:
        raise PacketError(f"not acceptable XML: {e}") from e
    if reader.ipoc_text is None:
        raise PacketError("no IPOC timestamp")
    text = "".join(reader.ipoc_text).strip()
    try:
        ipoc = int(text)
    except ValueError as e:
        raise PacketError(f"IPOC {text!r} is not an integer") from e
    if ipoc < 0:
        raise PacketError("no IPOC timestamp")
    return RobotPacket(ipoc, reader.values)


def _numbers(element, attributes: tuple[str, ...]) -> tuple[float, ...]:  # type: ignore[no-untyped-def]
    try:
        numbers: tuple[float, ...]
        if not attributes:
            numbers = (float(element.text),)
        else:
            numbers = tuple(float(element.attrib[a]) for a in attributes)
    except (KeyError, TypeError, ValueError) as e:
        raise PacketError(f"<{element.tag}> lacks a number: {e}") from e
    if not all(math.isfinite(v) for v in numbers):
        raise PacketError(f"<{element.tag}> holds a non-finite number")
    return numbers


class ResponseWriter:
    """Formats ``<Sen>`` answers for the configuration's ``RECEIVE`` layout.

    The template is built once; each answer only formats numbers into it. Elements other
    than the correction are sent with value 0 (e.g. a ``Stop`` flag) unless set.

    Args:
        config: the RSI configuration.
        digits: decimals of each number (mm and degrees: 6 digits is 1 nm, 1 µdeg).
    """

    def __init__(self, config: RsiConfig, digits: int = 6) -> None:
        self.sentype = config.sentype
        self.correction, self.kind = config.correction()
        self._layout = config.receive[self.correction].attributes
        others = []
        for name, element in config.receive.items():
            if name == self.correction:
                continue
            if element.attributes:
                attrs = " ".join(f'{a}="0"' for a in element.attributes)
                others.append(f"<{name} {attrs}/>")
            else:
                others.append(f"<{name}>0</{name}>")
        self._prefix = f'<Sen Type="{self.sentype}">' + "".join(others)
        fields = " ".join(f'{a}="{{:.{digits}f}}"' for a in self._layout)
        self._correction = f"<{self.correction} {fields}/>"

    def answer(self, correction: tuple[float, ...] | np.ndarray, ipoc: int) -> bytes:
        """The answer carrying ``correction`` (mm/deg, in the layout's order) and ``ipoc``."""
        body = self._correction.format(*correction)
        return f"{self._prefix}{body}<IPOC>{ipoc}</IPOC></Sen>".encode()


def parse_sensor_packet(data: bytes, config: RsiConfig) -> tuple[int, tuple[float, ...]]:
    """Parse a ``<Sen>`` answer (the robot's side): its IPOC and the correction values.

    Raises:
        PacketError: not an acceptable answer for ``config``.
    """
    root = _root(data, "Sen", "answer")
    name, _ = config.correction()
    element = root.find(name)
    text = root.findtext("IPOC")
    if element is None or text is None:
        raise PacketError(f"answer without <{name}> or <IPOC>")
    try:
        ipoc = int(text.strip())
    except ValueError as e:
        raise PacketError(f"IPOC {text!r} is not an integer") from e
    return ipoc, _numbers(element, config.receive[name].attributes)
