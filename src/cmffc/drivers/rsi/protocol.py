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
import re
from dataclasses import dataclass
from xml.parsers import expat

import defusedxml.ElementTree as SafeET  # type: ignore[import-untyped]
import numpy as np

from cmffc.drivers.rsi.config import RsiConfig
from cmffc.exceptions import CmffcError
from cmffc.model.spatial import abc_to_rotation, rotation_to_abc, xyzabc_to_pose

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
        return xyzabc_to_pose(*self.values[name])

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


#: XML's white space (``\s`` of a bytes pattern takes ``\v`` and ``\f`` too; XML does not).
_S = rb"[ \t\r\n]"
#: The characters of a decimal number as RSI writes one: digits, signs, a point, an
#: exponent; no NaN, no inf, no underscores. `float` takes the number from them or refuses
#: it (then expat reads the packet, and refuses it with its reason). A looser class than
#: a number's grammar, for speed: the pattern's match takes 2.2 µs, 3.5 with the grammar.
_NUMBER = rb"([-+.0-9eE]+)"
#: A name the pattern may hold as it is: one that XML reads as the same name.
_PLAIN_NAME = re.compile(r"[A-Za-z_][A-Za-z0-9_.-]*")


class _Layout:
    """The packet the configuration makes, as one anchored pattern: the common case, fast.

    A real robot writes its ``SEND`` elements in the file's order, each attribute in the
    layout's order, every value a decimal number, under ``<Rob Type="...">`` and with the
    ``IPOC`` last. A datagram matching that pattern in full is well-formed XML with no DTD,
    no entity, no comment and no other markup, so what expat would read from it is what the
    pattern's groups hold: the numbers are taken from them (5 µs instead of expat's 16 µs
    with its Python callbacks). Anything else (another order, white space inside a value,
    an element more or less, a text element, a non-finite or overflowing value) does not
    match, and expat reads it as before, with its checks and its error messages.
    """

    def __init__(self, config: RsiConfig) -> None:
        parts = [rb"<Rob" + _S + rb'+Type="[A-Za-z0-9_.:-]*"' + _S + rb"*>"]
        self.names: list[tuple[str, int]] = []  # each element and its count of numbers
        self.usable = True
        for name, element in config.send.items():
            plain = all(map(_PLAIN_NAME.fullmatch, (name, *element.attributes)))
            if (
                element.type in ("STRING", "BOOL")  # values expat skips
                or not element.attributes  # a text element
                or not plain
                or name in ("Rob", "IPOC")
                or len(set(element.attributes)) < len(element.attributes)  # not XML
            ):
                self.usable = False  # packets of such a layout are all expat's
                break
            tag = re.escape(name.encode())
            fields = b"".join(
                _S + rb"+" + re.escape(a.encode()) + rb'="' + _NUMBER + rb'"'
                for a in element.attributes
            )
            parts.append(_S + rb"*<" + tag + fields + _S + rb"*/>")
            self.names.append((name, len(element.attributes)))
        parts.append(_S + rb"*<IPOC>([0-9]+)</IPOC>" + _S + rb"*</Rob>" + _S + rb"*")
        self.pattern = re.compile(b"".join(parts))

    def read(self, data: bytes) -> RobotPacket | None:
        """The packet if ``data`` has the layout's shape and finite values, else None."""
        match = self.pattern.fullmatch(data)
        if match is None:
            return None
        groups = match.groups()
        try:
            numbers = tuple(map(float, groups[:-1]))
        except ValueError:
            return None  # "1e", "1.5.2", "--1": expat's path names the element
        if not all(map(math.isfinite, numbers)):
            return None  # an overflow (1e999): expat's path names the element
        values: dict[str, tuple[float, ...]] = {}
        i = 0
        for name, count in self.names:
            values[name] = numbers[i : i + count]
            i += count
        return RobotPacket(int(groups[-1]), values)


def _layout(config: RsiConfig) -> _Layout:
    """The configuration's `_Layout`, made once (kept in its ``__dict__``: it is frozen)."""
    layout: _Layout | None = config.__dict__.get("_layout")
    if layout is None:
        layout = config.__dict__["_layout"] = _Layout(config)
    return layout


def parse_robot_packet(data: bytes, config: RsiConfig) -> RobotPacket:
    """Parse and check a ``<Rob>`` datagram against the configuration's ``SEND`` layout.

    It runs once per cycle. A packet in the layout's own shape (as a robot writes it) is
    read by one anchored pattern (`_Layout`: about 5 µs); any other is read with expat's
    callbacks rather than a tree (16 µs instead of defusedxml's 180 µs here), with
    defusedxml's protections for this two-level format: no DTD, no entity declarations,
    no external entities (an undefined entity is an XML error), at most
    `MAX_PACKET_BYTES`. The two give the same packet wherever both read one (tested).

    Raises:
        PacketError: the datagram is not an acceptable robot packet (see module doc).
    """
    if len(data) > MAX_PACKET_BYTES:
        raise PacketError(f"packet of {len(data)} bytes (at most {MAX_PACKET_BYTES})")
    layout = _layout(config)
    if layout.usable:
        packet = layout.read(data)
        if packet is not None:
            return packet
    return _parse_with_expat(data, config)


def _parse_with_expat(data: bytes, config: RsiConfig) -> RobotPacket:
    """`parse_robot_packet` for any packet: expat's callbacks, every check."""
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
        # Python floats: numpy's float64 formats the same digits in twice the time
        values = correction.tolist() if isinstance(correction, np.ndarray) else correction
        body = self._correction.format(*values)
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
