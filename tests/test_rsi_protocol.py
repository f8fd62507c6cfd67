"""RSI configuration and datagrams: the layout read from the file, hostile input refused."""

from __future__ import annotations

import contextlib
from importlib import resources

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from cmffc import ConfigError
from cmffc.drivers.rsi.config import parse_config
from cmffc.drivers.rsi.protocol import (
    PacketError,
    ResponseWriter,
    _layout,
    _parse_with_expat,
    abc_to_rotation,
    parse_robot_packet,
    parse_sensor_packet,
    rotation_to_abc,
)
from cmffc.drivers.rsi.session import (
    CorrectionLimits,
    apply_correction,
    check_cycle,
    correction_between,
    parse_address,
)
from cmffc.model.spatial import xyzabc_to_pose

SHIPPED = (resources.files("cmffc.drivers.rsi") / "data" / "cmffc_EthernetConfig.xml").read_text()
CONFIG = parse_config(SHIPPED, "shipped.xml")
AXIS = (
    """<ROOT><CONFIG><IP_NUMBER>127.0.0.1</IP_NUMBER><PORT>49152</PORT>
<SENTYPE>ImFree</SENTYPE><ONLYSEND>FALSE</ONLYSEND></CONFIG>
<SEND><ELEMENTS><ELEMENT TAG="DEF_AIPos" TYPE="DOUBLE" INDX="INTERNAL"/>
<ELEMENT TAG="DEF_Delay" TYPE="LONG" INDX="INTERNAL"/></ELEMENTS></SEND>
<RECEIVE><ELEMENTS><ELEMENT TAG="Stop" TYPE="BOOL" INDX="1"/>
"""
    + "".join(f'<ELEMENT TAG="AK.A{i}" TYPE="DOUBLE" INDX="{i + 1}"/>' for i in range(1, 7))
    + """
</ELEMENTS></RECEIVE></ROOT>"""
)
GOOD = (
    b'<Rob Type="KUKA"><RIst X="596.3" Y="-150.1" Z="657.5" A="0" B="90" C="0"/>'
    b'<AIPos A1="0" A2="45" A3="-180" A4="0" A5="45" A6="0"/><Delay D="0"/>'
    b'<FT Fx="-0.5" Fy="0" Fz="0" Mx="0" My="0" Mz="0"/><IPOC>4208163608</IPOC></Rob>'
)


def test_layout_comes_from_the_file():
    assert CONFIG.port == 49152
    assert CONFIG.sentype == "cmffc"
    assert CONFIG.send["RIst"].attributes == ("X", "Y", "Z", "A", "B", "C")
    assert CONFIG.send["FT"].attributes == ("Fx", "Fy", "Fz", "Mx", "My", "Mz")
    assert CONFIG.correction() == ("RKorr", "cartesian")


def test_an_axis_correction_is_found_by_its_attributes_whatever_its_name():
    config = parse_config(AXIS)
    assert config.correction() == ("AK", "axis")
    answer = ResponseWriter(config).answer(np.arange(6.0), 77)
    assert b'<Sen Type="ImFree"><Stop>0</Stop><AK A1="0.000000"' in answer
    assert parse_sensor_packet(answer, config) == (77, (0.0, 1.0, 2.0, 3.0, 4.0, 5.0))


@pytest.mark.parametrize(
    ("text", "match"),
    [
        ("<ROOT/>", "no CONFIG"),
        ("<ROOT><CONFIG><IP_NUMBER>1.2.3.4</IP_NUMBER></CONFIG></ROOT>", "PORT is missing"),
        ("<ROOT><CONFIG><IP_NUMBER>x</IP_NUMBER><PORT>99999</PORT></CONFIG></ROOT>", "1..65535"),
        ("<ROOT><CONFIG>", "not a usable"),
        ('<!DOCTYPE r [<!ENTITY a "x">]><ROOT>&a;</ROOT>', "not a usable"),
    ],
)
def test_bad_configurations_are_refused_with_the_reason(text, match):
    with pytest.raises(ConfigError, match=match):
        parse_config(text, "robot.xml")


def test_a_configuration_without_a_correction_element_is_refused():
    config = parse_config(SHIPPED.replace("RKorr.C", "RKorr.W"))
    with pytest.raises(ConfigError, match="exactly one correction"):
        config.correction()


def test_a_good_robot_packet_is_read_in_si_units():
    packet = parse_robot_packet(GOOD, CONFIG)
    assert packet.ipoc == 4208163608
    np.testing.assert_allclose(packet.axes(), np.radians([0, 45, -180, 0, 45, 0]))
    np.testing.assert_allclose(packet.pose()[:3, 3], [0.5963, -0.1501, 0.6575])
    np.testing.assert_allclose(packet.pose()[:3, :3], abc_to_rotation(0, 90, 0))


BILLION_LAUGHS = (
    b'<?xml version="1.0"?><!DOCTYPE lolz [<!ENTITY lol "lol">'
    b'<!ENTITY lol2 "&lol;&lol;&lol;&lol;&lol;&lol;&lol;&lol;&lol;&lol;">'
    b'<!ENTITY lol3 "&lol2;&lol2;&lol2;&lol2;&lol2;&lol2;&lol2;&lol2;">]>'
    b"<Rob><IPOC>&lol3;</IPOC></Rob>"
)


@pytest.mark.parametrize(
    ("data", "match"),
    [
        (BILLION_LAUGHS, "not acceptable XML"),
        (b'<!DOCTYPE Rob SYSTEM "http://x/y.dtd"><Rob><IPOC>1</IPOC></Rob>', "not acceptable"),
        (b"<Rob>" + b"<a>" * 50 + b"</a>" * 50 + b"<IPOC>1</IPOC></Rob>", "two levels"),
        (b'<Rob><RIst X="' + b"9" * 10000 + b'"/><IPOC>1</IPOC></Rob>', "bytes"),
        (GOOD.replace(b"<IPOC>4208163608</IPOC>", b""), "no IPOC"),
        (GOOD.replace(b"4208163608", b"12ab"), "not an integer"),
        (GOOD.replace(b'A2="45"', b'A2="nan"'), "non-finite"),
        (GOOD.replace(b'A2="45"', b""), "lacks a number"),
        (GOOD.replace(b"Rob", b"Sen"), "expected <Rob>"),
        (b"\x00\xff garbage", "not acceptable XML"),
    ],
)
def test_hostile_or_malformed_packets_are_rejected_not_crashing(data, match):
    with pytest.raises(PacketError, match=match):
        parse_robot_packet(data, CONFIG)


@settings(max_examples=300, deadline=None)
@given(st.binary(max_size=400))
def test_random_bytes_never_raise_anything_but_a_packet_error(data):
    with contextlib.suppress(PacketError):
        parse_robot_packet(data, CONFIG)


def _outcome(parse, data, config):
    """What a parser makes of ``data``: the packet, or that it refused it."""
    try:
        return parse(data, config)
    except PacketError:
        return "refused"


def test_the_layout_pattern_reads_a_robots_packet_itself():
    # the common case must take the fast path, or the test below compares expat with itself
    packet = _layout(CONFIG).read(GOOD)
    assert packet is not None
    assert packet == _parse_with_expat(GOOD, CONFIG)
    assert (
        _layout(parse_config(AXIS)).read(
            b'<Rob Type="KUKA"><AIPos A1="1" A2="2" A3="3" '
            b'A4="4" A5="5" A6="6"/><Delay D="0"/>'
            b"<IPOC>7</IPOC></Rob>"
        )
        is not None
    )


plain_number = st.one_of(
    st.floats(allow_nan=False, allow_infinity=False).map(repr),
    st.floats(-1e4, 1e4).map("{:.6f}".format),
    st.integers(-(10**6), 10**6).map(str),
)
odd_number = st.sampled_from(
    ["nan", "inf", "-0", "+1.5", ".5", "5.", "1e999", "1_0", " 1", "1e", "--1", "1.5.2", ""]
)
gap = st.sampled_from(["", " ", "\n", "\r\n\t"])
odd_gap = st.sampled_from(["\x0b", "\x0c", "\xa0", "x"])


def _mostly(draw, usual, odd, one_in=40):
    """``usual``'s value, and ``odd``'s once in ``one_in`` draws or so."""
    return draw(odd if draw(st.integers(0, one_in - 1)) == 0 else usual)


@st.composite
def packets_of_the_layout(draw):
    """Packets written as a robot writes them, then varied where a parser may differ."""
    space = draw(st.sampled_from([" ", "  ", "\t"]))
    parts = [f'<Rob{space}Type="KUKA">']
    for name, element in CONFIG.send.items():
        fields = "".join(
            f' {a}="{_mostly(draw, plain_number, odd_number)}"' for a in element.attributes
        )
        parts.append(f"{_mostly(draw, gap, odd_gap)}<{name}{fields}{_mostly(draw, gap, odd_gap)}/>")
    ipoc = _mostly(draw, st.sampled_from(["4208163608", "0"]), st.sampled_from([" 12", "-3", "+4"]))
    parts.append(f"{draw(gap)}<IPOC>{ipoc}</IPOC>{draw(gap)}</Rob>{draw(gap)}")
    data = "".join(parts).encode("latin-1")
    # then, in half of them, a byte changed, added or removed somewhere
    edit = draw(st.integers(0, 5))
    if edit < 3 and data:
        at = draw(st.integers(0, len(data) - 1))
        byte = bytes([draw(st.sampled_from(b' "<>/=&;!?-xX09.\x00\xff'))])
        data = (
            data[:at] + byte + data[at + 1 :]
            if edit == 0
            else data[:at] + byte + data[at:]
            if edit == 1
            else data[:at] + data[at + 1 :]
        )
    return data


@settings(max_examples=1500, deadline=None)
@given(packets_of_the_layout())
def test_the_layout_pattern_and_expat_agree_on_every_packet(data):
    assert _outcome(parse_robot_packet, data, CONFIG) == _outcome(_parse_with_expat, data, CONFIG)


@settings(max_examples=300, deadline=None)
@given(st.binary(max_size=400))
def test_the_layout_pattern_and_expat_agree_on_random_bytes(data):
    assert _outcome(parse_robot_packet, data, CONFIG) == _outcome(_parse_with_expat, data, CONFIG)


@pytest.mark.parametrize(
    "data",
    [
        GOOD.replace(b'Fy="0"', b'Fy="0" Fy="1"'),  # a duplicate attribute: not XML
        GOOD.replace(b"<Delay", b"<!-- c --><Delay"),
        GOOD.replace(b'<Delay D="0"/>', b'<Delay D="0"></Delay>'),
        GOOD.replace(b"<Rob", b'<?xml version="1.0"?><Rob'),
        GOOD.replace(b'B="90"', b'B="1e999"'),
        GOOD.replace(b"</Rob>", b"</Rob><Rob/>"),
        GOOD.replace(b'C="0"', b'C="0&#48;"'),
    ],
)
def test_packets_out_of_the_layouts_shape_are_expats(data):
    assert _layout(CONFIG).read(data) is None
    assert _outcome(parse_robot_packet, data, CONFIG) == _outcome(_parse_with_expat, data, CONFIG)


angles = st.floats(-179.0, 179.0)


@given(a=angles, b=st.floats(-89.0, 89.0), c=angles)
def test_kuka_abc_round_trip(a, b, c):
    np.testing.assert_allclose(rotation_to_abc(abc_to_rotation(a, b, c)), (a, b, c), atol=1e-7)


@given(
    xyz=st.tuples(*[st.floats(-3000.0, 3000.0)] * 3), a=angles, b=st.floats(-89.0, 89.0), c=angles
)
def test_a_kuka_frame_is_the_transform_of_its_rotation_and_its_point(xyz, a, b, c):
    pose = xyzabc_to_pose(*xyz, a, b, c)
    np.testing.assert_allclose(pose[:3, :3], abc_to_rotation(a, b, c), rtol=0, atol=1e-15)
    np.testing.assert_allclose(pose[:3, 3], np.array(xyz) / 1000.0, rtol=1e-15, atol=0)
    np.testing.assert_array_equal(pose[3], [0.0, 0.0, 0.0, 1.0])


def test_abc_is_rz_ry_rx():
    import pinocchio as pin

    r = abc_to_rotation(30.0, -20.0, 50.0)
    rz, ry, rx = (pin.exp3(np.radians(v) * np.eye(3)[i]) for v, i in ((30, 2), (-20, 1), (50, 0)))
    np.testing.assert_allclose(r, rz @ ry @ rx, atol=1e-12)


def test_correction_and_its_application_are_inverse():
    start = np.eye(4)
    start[:3, 3] = (0.5, -0.1, 0.6)
    end = np.eye(4)
    end[:3, :3] = abc_to_rotation(1.0, -2.0, 0.5)
    end[:3, 3] = (0.501, -0.1, 0.6005)
    c = correction_between(start, end)
    np.testing.assert_allclose(c[:3], [1.0, 0.0, 0.5])
    np.testing.assert_allclose(apply_correction(start, c), end, atol=1e-12)


def test_correction_limits_cut_the_step_and_the_total():
    limits = CorrectionLimits(per_cycle_mm=1.0, per_cycle_deg=0.1, total_mm=5.0, total_deg=1.0)
    out, hit = limits.clamp("cartesian", np.zeros(6), np.array([3.0, 0.5, 0, 0.5, 0, 0]))
    assert hit
    np.testing.assert_allclose(out, [1.0, 0.5, 0, 0.1, 0, 0])
    out, hit = limits.clamp("cartesian", np.full(6, 4.5), np.full(6, 9.0))
    np.testing.assert_allclose(out[:3], 5.0)
    np.testing.assert_allclose(out[3:], 1.0)
    out, hit = limits.clamp("axis", np.zeros(6), np.full(6, 0.05))
    assert not hit
    # a small step across zero is no clip, though previous + step rounds (it did count)
    rng = np.random.default_rng(0)
    while True:  # small corrections on both sides of zero: most pairs round somewhere
        previous, wanted = rng.uniform(-0.01, 0.01, 6), rng.uniform(-0.01, 0.01, 6)
        if not np.array_equal(previous + (wanted - previous), wanted):
            break
    out, hit = limits.clamp("cartesian", previous, wanted)
    assert not hit
    np.testing.assert_array_equal(out, wanted)


@pytest.mark.parametrize("text", ["localhost", "1.2.3.4:", ":80", "h:0", "h:70000", "h:x"])
def test_bad_addresses_name_the_option(text):
    with pytest.raises(ConfigError, match="--listen"):
        parse_address(text, "--listen")


def test_rsi_cycles_are_4_or_12_ms():
    assert check_cycle(4) == 0.004
    assert check_cycle(12) == 0.012
    with pytest.raises(ConfigError, match="4 ms"):
        check_cycle(10)
