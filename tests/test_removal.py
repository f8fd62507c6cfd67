"""What a job removes (Preston's law): the map, its volume, its profile, its inputs."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from cmffc.analysis.removal import Process, grid_sites, removal
from cmffc.exceptions import ConfigError
from cmffc.scenario import build
from cmffc.scenario.cases import scenario
from cmffc.scenario.removal import RPM, process_of, removal_of

KP = 1e-12  # m²/N


@pytest.fixture(scope="module")
def plane_run():
    """The shipped plane job (one straight 0.2-m stroke at 10 N), run once."""
    spec = scenario("polish-plane-ur5")
    built = build(spec)
    return spec, built, built.run().columns()


def log_arrays(columns):
    t = columns["t"]
    force = columns["contact_force"]
    position = np.stack([columns[f"actual_{a}"] for a in "xyz"], axis=1)
    return t, force, position


def preston_volume(columns, surface, process, mean_speed):
    """k_p Σ F v̄_rel Δt over the samples in contact, from the log's own columns.

    ``mean_speed(v_tangential, n, force)`` is the pressure-weighted mean relative speed.
    """
    t, force, position = log_arrays(columns)
    velocity = np.gradient(position, t, axis=0)
    dt = np.diff(t, append=t[-1] + (t[-1] - t[-2]))
    total = 0.0
    for k in np.flatnonzero(force > process.contact_threshold):
        n = surface.surface_normal(position[k])
        v = velocity[k] - (velocity[k] @ n) * n
        total += process.preston * force[k] * mean_speed(v, n, force[k]) * dt[k]
    return total


def cell_mean_chord(y, a, h):
    """2√(a² − y²) averaged over [y − h/2, y + h/2]: a site's cell's mean."""

    def primitive(z):
        z = np.clip(z, -a, a)
        return 0.5 * (z * np.sqrt(a * a - z * z) + a * a * np.arcsin(z / a))

    return 2.0 * (primitive(y + h / 2) - primitive(y - h / 2)) / h


def test_a_flat_pad_along_one_stroke_removes_the_chord_profile(plane_run):
    spec, built, columns = plane_run
    a = 0.01
    spec = spec.replace({"process": {"preston": KP, "pad": "flat", "pad_radius": a}})
    result = removal_of(spec, built.plane, columns)
    _, force, _ = log_arrays(columns)
    track = result.track
    # the stroke's line on the plane: along base x, projected
    n = built.plane.normal
    along = np.array([1.0, 0.0, 0.0]) - n[0] * n
    along /= np.linalg.norm(along)
    across = np.cross(n, along)
    start = track[0]
    s_track = (track - start) @ along
    middle = np.abs(s_track - 0.1) < 0.04
    offset = float(np.mean((track[middle] - start) @ across))  # the tool's own path
    f = float(np.mean(force[force > 0.5][np.abs(s_track - 0.1) < 0.04]))
    points = result.sites.points
    s = (points - start) @ along
    y = (points - start) @ across - offset
    away = np.abs(s - 0.1) < 0.03  # away from the stroke's ends (its length: 0.2 m)
    h = result.sites.spacing
    expected = KP * f / (math.pi * a * a) * cell_mean_chord(y[away], a, h)
    peak = KP * f / (math.pi * a * a) * 2.0 * a
    assert np.count_nonzero(away & (np.abs(y) < a)) > 20
    assert np.max(np.abs(result.depth[away] - expected)) < 0.02 * peak
    # and against the profile at the sites themselves, inside the rim's cell
    inner = away & (np.abs(y) < a - h)
    point = KP * f / (math.pi * a * a) * 2.0 * np.sqrt(a * a - y[inner] ** 2)
    assert np.max(np.abs(result.depth[inner] - point)) < 0.02 * peak


def test_the_removed_volume_is_preston_s_law_integrated_over_the_contact(plane_run):
    spec, built, columns = plane_run
    spec = spec.replace({"process": {"preston": KP, "pad": "flat", "pad_radius": 0.008}})
    result = removal_of(spec, built.plane, columns)
    process = process_of(spec)
    expected = preston_volume(columns, built.plane, process, lambda v, n, f: np.linalg.norm(v))
    assert result.summary().removed_volume == pytest.approx(expected, rel=0.01)


def test_a_spindle_and_an_orbit_add_their_speed_over_the_pad(plane_run):
    spec, built, columns = plane_run
    a, e, spin, orbit = 0.008, 0.002, 600.0, 900.0
    spec = spec.replace(
        {
            "process": {
                "preston": KP,
                "pad": "flat",
                "pad_radius": a,
                "spindle_speed": spin,
                "orbit_eccentricity": e,
                "orbit_speed": orbit,
            }
        }
    )
    result = removal_of(spec, built.plane, columns)
    process = process_of(spec)
    # the mean speed over the pad, by a polar quadrature of the disc and of the orbit
    r = (np.arange(40) + 0.5) / 40 * a
    theta = 2 * np.pi * (np.arange(64) + 0.5) / 64
    rr, tt = np.meshgrid(r, theta, indexing="ij")
    weight = (rr / rr.sum()).ravel()
    phases = 2 * np.pi * np.arange(36) / 36

    def mean_speed(v, n, force):
        a1 = np.cross(n, [1.0, 0.0, 0.0])
        a1 /= np.linalg.norm(a1)
        a2 = np.cross(n, a1)
        rel = (np.cos(tt) * rr).reshape(-1, 1) * a1 + (np.sin(tt) * rr).reshape(-1, 1) * a2
        total = 0.0
        for phi in phases:
            orbit_v = e * orbit * RPM * (-np.sin(phi) * a1 + np.cos(phi) * a2)
            speed = np.linalg.norm(v + orbit_v + spin * RPM * np.cross(n, rel), axis=1)
            total += float(weight @ speed) / len(phases)
        return total

    expected = preston_volume(columns, built.plane, process, mean_speed)
    assert result.summary().removed_volume == pytest.approx(expected, rel=0.01)
    # the spindle dominates: ω·2a/3 at the mean radius, about 0.34 m/s against 0.05 m/s
    plain = preston_volume(columns, built.plane, process, lambda v, n, f: np.linalg.norm(v))
    assert result.summary().removed_volume > 3.0 * plain


def test_a_ball_presses_a_hertz_contact_and_conserves_its_volume():
    spec = scenario("polish-sphere-ur5")
    radius, e_pad, e_part = 0.01, 5e6, 7e10
    spec = spec.replace(
        {
            "process": {
                "preston": KP,
                "pad": "ball",
                "ball_radius": radius,
                "pad_modulus": e_pad,
                "part_modulus": e_part,
            }
        }
    )
    process = process_of(spec)
    e_star = 1.0 / ((1 - 0.45**2) / e_pad + (1 - 0.3**2) / e_part)
    assert process.effective_modulus == pytest.approx(e_star, rel=1e-12)
    assert process.contact_radius(10.0) == pytest.approx(
        (3 * 10.0 * radius / (4 * e_star)) ** (1 / 3), rel=1e-12
    )
    built = build(spec)
    columns = built.run().columns()
    result = removal_of(spec, built.plane, columns)
    expected = preston_volume(columns, built.plane, process, lambda v, n, f: np.linalg.norm(v))
    assert result.summary().removed_volume == pytest.approx(expected, rel=0.01)
    summary = result.summary()
    assert summary.removal_mean > 0
    assert 0 < summary.coverage_percent <= 100


def test_removal_from_the_log_file_is_simulate_s_own_map(tmp_path):
    from cmffc.cli.main import main

    text = scenario_text_with_process()
    file = tmp_path / "plane.toml"
    file.write_text(text)
    assert main(["simulate", str(file), "--out", str(tmp_path / "sim")]) == 0
    name = "polish-plane-ur5"
    log = tmp_path / "sim" / f"{name}.csv"
    assert main(["removal", str(log), str(file), "--out", str(tmp_path / "again")]) == 0
    first = np.load(tmp_path / "sim" / f"{name}_removal.npz")
    again = np.load(tmp_path / "again" / f"{name}_removal.npz")
    for key in ("points", "normals", "area"):
        np.testing.assert_allclose(again[key], first[key], rtol=1e-9, atol=0)
    scale = np.max(first["depth"])
    assert scale > 0
    assert np.max(np.abs(again["depth"] - first["depth"])) <= 1e-9 * scale
    assert (tmp_path / "sim" / f"{name}_removal.png").stat().st_size > 0


def scenario_text_with_process() -> str:
    from cmffc.scenario.cases import scenario_text

    return (
        scenario_text("polish-plane-ur5")
        + '\n[process]\npreston = 1e-12\npad = "flat"\npad_radius = 0.01\n'
    )


@pytest.mark.parametrize(
    ("process", "message"),
    [
        ({"preston": -1e-12, "pad_radius": 0.01}, "process.preston"),
        ({"preston": math.nan, "pad_radius": 0.01}, "process.preston"),
        ({"preston": 1e-12}, "process.pad_radius: required"),
        ({"preston": 1e-12, "pad": "ball", "ball_radius": 0.01}, "process.pad_modulus: required"),
        (
            {"preston": 1e-12, "pad": "ball", "ball_radius": 0.01, "pad_modulus": 1e7},
            "process.part_modulus: required",
        ),
        ({"preston": 1e-12, "pad": "disc", "pad_radius": 0.01}, "process.pad"),
        (
            {
                "preston": 1e-12,
                "pad": "ball",
                "ball_radius": 0.01,
                "pad_modulus": 1e7,
                "part_modulus": 7e10,
                "pad_radius": 0.01,
            },
            "process.pad_radius = 0.01 does not apply",
        ),
        ({"preston": 1e-12, "pad_radius": 0.01, "orbit_eccentricity": 0.003}, "orbit_speed"),
        ({"preston": 1e-12, "pad_radius": 0.01, "spindle_speed": -100.0}, "process.spindle_speed"),
        ({"preston": 1e-12, "pad_radius": -0.01}, "process.pad_radius"),
        ({"preston": 1e-12, "pad_radius": 0.01, "target_depth": 0.0}, "process.target_depth"),
        ({"preston": 1e-12, "pad_radius": 0.01, "pad_poisson": 0.5}, "process.pad_poisson"),
        ({"preston": 1e-12, "pad_radius": 0.01, "grit": 120}, "process.grit: unknown key"),
    ],
)
def test_bad_process_values_are_refused_with_the_key_path(process, message):
    with pytest.raises(ConfigError, match=message.replace("(", r"\(")):
        scenario("polish-plane-ur5").replace({"process": process})


def test_a_grid_coarser_than_the_contact_is_refused(plane_run):
    spec, built, columns = plane_run
    spec = spec.replace({"process": {"preston": KP, "pad_radius": 0.004, "resolution": 0.003}})
    with pytest.raises(ConfigError, match=r"process\.resolution = 0\.003 m is coarser"):
        removal_of(spec, built.plane, columns)


def test_a_log_without_the_columns_or_the_contact_is_refused(plane_run):
    spec, built, columns = plane_run
    spec = spec.replace({"process": {"preston": KP, "pad_radius": 0.01}})
    partial = {k: v for k, v in columns.items() if k != "actual_y"}
    with pytest.raises(ConfigError, match="no column actual_y"):
        removal_of(spec, built.plane, partial, "LOG 'x.csv'")
    air = dict(columns, contact_force=np.zeros_like(columns["t"]))
    with pytest.raises(ConfigError, match=r"no sample with a contact force above 0\.5 N"):
        removal_of(spec, built.plane, air)


def test_a_pad_over_the_part_s_edge_presses_harder_on_what_it_still_touches(plane_run):
    _, built, columns = plane_run
    process = Process(preston=KP, pad="flat", pad_radius=0.01)
    _, force, position = log_arrays(columns)
    contact = force > 0.5
    feet = np.array(
        [x + built.plane.penetration(x) * built.plane.normal for x in position[contact]]
    )
    whole = grid_sites(built.plane, feet, built.plane.normal, 0.0025, 0.015)
    # cut the part along the stroke's centre line: half the pad hangs over its edge
    n = built.plane.normal
    across = np.cross(n, np.array([1.0, 0.0, 0.0]) - n[0] * n)
    across /= np.linalg.norm(across)
    centre = float(np.mean(feet @ across))
    keep = whole.points @ across >= centre
    half = type(whole)(
        whole.points[keep],
        whole.normals[keep],
        whole.area[keep],
        whole.spacing,
        whole.region[keep],
    )
    full = removal(columns, built.plane, process, whole)
    over = removal(columns, built.plane, process, half)
    # the same volume, on half the area: about twice as deep along the edge
    assert over.summary().removed_volume == pytest.approx(full.summary().removed_volume, rel=0.01)
    edge = np.abs(half.points @ across - centre) < 0.003
    inner = np.abs(whole.points @ across - centre) < 0.003
    ratio = np.max(over.depth[edge]) / np.max(full.depth[inner])
    assert 1.6 < ratio < 2.4


def test_the_process_keys_are_in_si_inside():
    spec = scenario("polish-plane-ur5").replace(
        {"process": {"preston": KP, "pad_radius": 0.01, "spindle_speed": 60.0}}
    )
    process = process_of(spec)
    assert process.spindle_speed == pytest.approx(2 * math.pi)  # 60 rpm: one turn a second
    assert process.contact_threshold == spec.controller.contact_threshold


def test_no_process_computes_nothing(plane_run):
    spec, built, columns = plane_run
    assert removal_of(spec, built.plane, columns) is None


def test_the_removal_command_refuses_a_scenario_without_a_process(tmp_path, capsys):
    from cmffc.cli.main import main
    from cmffc.scenario.cases import scenario_text

    file = tmp_path / "plain.toml"
    file.write_text(scenario_text("polish-plane-ur5"))
    log = tmp_path / "log.csv"
    log.write_text("t,contact_force\n0,0\n")
    assert main(["removal", str(log), str(file)]) == 2
    assert "no [process] section" in capsys.readouterr().err


# -- an even removal -----------------------------------------------------------------------

EXAMPLE = Path(__file__).parents[1] / "examples" / "mesh"


def test_even_removal_refuses_a_process_whose_depth_ignores_the_feed():
    pytest.importorskip("trimesh")
    from cmffc.analysis.feed import even_feed
    from cmffc.scenario import load
    from cmffc.scenario.removal import mesh_sites

    spec, folder = load(EXAMPLE / "polish-freeform-ur5.toml")
    built = build(spec, folder)
    plain = Process(preston=KP, pad="flat", pad_radius=0.005)  # no spindle, no orbit
    sites = mesh_sites(spec, built.plane)
    with pytest.raises(ConfigError, match="does not depend on the feed"):
        even_feed(built.supervisor.job, sites, plain, 10.0, 0.02, 0.08)
    spinning = process_of(spec)
    with pytest.raises(ConfigError, match=r"must bracket path\.speed"):
        even_feed(built.supervisor.job, sites, spinning, 10.0, 0.05, 0.08)


def test_feeds_that_do_not_match_the_plan_are_refused(tmp_path):
    pytest.importorskip("trimesh")
    from cmffc.scenario import load

    spec, folder = load(EXAMPLE / "polish-freeform-ur5.toml")
    feeds = tmp_path / "feeds.csv"
    cases = {
        "segment,waypoint,speed\n0,0,0.04\n0,1,0.04\n": "gives segment 0 2 feeds for its 577",
        "segment,waypoint,speed\n0,0,0.04\n0,2,0.04\n": "is not the plan's next waypoint",
        "segment,waypoint,speed\n0,0,-0.04\n": r"speed = '-0\.04' m/s",
        "segment,waypoint\n0,0\n": "needs the columns segment, waypoint, speed",
    }
    for text, message in cases.items():
        feeds.write_text(text)
        changed = spec.replace({"path.feeds": str(feeds)})
        with pytest.raises(ConfigError, match=message):
            build(changed, folder)


@pytest.mark.slow  # the slower tier: the shipped CAD job run twice, 45 s of job each
def test_an_even_feed_evens_the_removal_of_the_shipped_cad_job(tmp_path, capsys):
    pytest.importorskip("trimesh")
    from cmffc.cli.main import main

    example = EXAMPLE / "polish-freeform-ur5.toml"
    assert main(["plan", str(example), "--out", str(tmp_path / "plan"), "--even-removal"]) == 0
    said = capsys.readouterr().out
    assert "removal std/mean" in said
    evened = tmp_path / "plan" / "polish-freeform-ur5_even.toml"
    assert evened.is_file()
    assert main(["simulate", str(example), "--out", str(tmp_path / "before")]) == 0
    assert main(["simulate", str(evened), "--out", str(tmp_path / "after")]) == 0
    said = capsys.readouterr().out
    assert "step-limit" not in said  # the feeds stay within the guard's limits

    def summary(folder, name):
        z = np.load(tmp_path / folder / f"{name}_removal.npz")
        a, d, r = z["area"][z["region"]], z["depth"][z["region"]], z["region"]
        mean = np.sum(a * d) / np.sum(a)
        std = np.sqrt(np.sum(a * (d - mean) ** 2) / np.sum(a))
        return 100 * std / mean, mean, r.sum()

    std_before, mean_before, _ = summary("before", "polish-freeform-ur5")
    std_after, mean_after, _ = summary("after", "polish-freeform-ur5-even")
    # measured: 87 % -> 57 %; the mean depth kept (the target is the uniform feed's mean)
    assert std_after < 0.8 * std_before
    assert mean_after == pytest.approx(mean_before, rel=0.1)


def test_a_height_field_s_grid_lies_on_it_with_its_normals():
    from cmffc.scenario import load

    spec, folder = load(
        Path(__file__).parents[1] / "examples" / "heightfield" / "polish-heightfield-ur5.toml"
    )
    built = build(spec, folder)
    part = built.plane
    start = part.point
    feet = np.array([start, start + 0.05 * np.array([1.0, 0.0, 0.0])])
    sites = grid_sites(part, feet, part.normal, 0.002, 0.01)
    assert len(sites.points) > 100
    depth = np.array([part.penetration(x) for x in sites.points])
    assert np.max(np.abs(depth)) < 1e-9
    normals = np.array([part.surface_normal(x) for x in sites.points])
    np.testing.assert_allclose(sites.normals, normals, atol=1e-9)
    # each cell's area over the cosine of the slope: at least the cell, never 5 times it
    assert np.all(sites.area >= 0.002**2 * (1 - 1e-12))
    assert np.all(sites.area <= 5 * 0.002**2)
