"""Paths planned on a part: rows, the outline and CL data; the job that works them."""

from __future__ import annotations

import itertools
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from cmffc.control.paths import SurfaceJob, SurfaceSegment
from cmffc.control.planning import cl_segments, mesh_boundary, mesh_raster, read_cl
from cmffc.exceptions import ConfigError
from cmffc.world.mesh import MeshSurface, load_mesh

trimesh = pytest.importorskip("trimesh")

EXAMPLE = Path(__file__).parents[1] / "examples" / "mesh"
HOLE_CENTRE, HOLE_RADIUS = np.array([0.010, 0.012]), 0.010  # make_part.py's, in m


@pytest.fixture(scope="module")
def part():
    """The shipped free-form part in its own frame (m), approached from above."""
    read = load_mesh(EXAMPLE / "freeform-part.stl", "mm")
    return MeshSurface(read.vertices, read.faces, [0, 0, 0.1], [0, 0, -1], 1e4, 0.0)


@pytest.fixture(scope="module")
def rows(part):
    """``cmffc plan``'s rows on the part: 5 mm apart, the whole region (margin 0)."""
    return mesh_raster(part, [0, 0, -1], [1, 0, 0], 0.005, 0.002)


def top(points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The part's true top (make_part.py's function) under ``points``: heights [m], normals."""
    sys.path.insert(0, str(EXAMPLE))
    try:
        from make_part import top_height
    finally:
        sys.path.pop(0)
    u, v = points[:, 0] * 1e3, points[:, 1] * 1e3
    h = 1e-6
    height = top_height(u, v) * 1e-3
    du = (top_height(u + h, v) - top_height(u - h, v)) / (2 * h)
    dv = (top_height(u, v + h) - top_height(u, v - h)) / (2 * h)
    normals = np.stack([-du, -dv, np.ones_like(du)], axis=1)
    return height, normals / np.linalg.norm(normals, axis=1, keepdims=True)


def nearest_on_facets(surface: MeshSurface, points: np.ndarray, candidates: int = 16):
    """Each point's distance to the facets (flat triangles) and the face and barycentrics
    of the nearest one, over the faces with the nearest centroids (clamped barycentrics:
    the point found lies on the triangle, so the distance is an upper bound)."""
    from scipy.spatial import cKDTree

    v, f = surface.vertices, surface.faces
    tree = cKDTree(v[f].mean(axis=1))
    _, near = tree.query(points, k=candidates)
    best = np.full(len(points), np.inf)
    face = np.zeros(len(points), dtype=int)
    bary = np.zeros((len(points), 3))
    for c in range(candidates):
        idx = near[:, c]
        a, b, cc = v[f[idx, 0]], v[f[idx, 1]], v[f[idx, 2]]
        e1, e2, d = b - a, cc - a, points - a
        g11, g12, g22 = (e1 * e1).sum(1), (e1 * e2).sum(1), (e2 * e2).sum(1)
        r1, r2 = (d * e1).sum(1), (d * e2).sum(1)
        det = g11 * g22 - g12 * g12
        b1 = (g22 * r1 - g12 * r2) / det
        b2 = (g11 * r2 - g12 * r1) / det
        w = np.clip(np.stack([1 - b1 - b2, b1, b2], 1), 0, None)
        w /= w.sum(1, keepdims=True)
        q = w[:, :1] * a + w[:, 1:2] * b + w[:, 2:] * cc
        dist = np.linalg.norm(points - q, axis=1)
        better = dist < best
        best[better], face[better], bary[better] = dist[better], idx[better], w[better]
    return best, face, bary


def distance_to_polyline(points: np.ndarray, line: np.ndarray) -> np.ndarray:
    a, b = line[:-1], line[1:]
    ab = b - a
    t = np.clip(((points[:, None] - a[None]) * ab[None]).sum(2) / (ab * ab).sum(1)[None], 0, 1)
    nearest = a[None] + t[..., None] * ab[None]
    return np.sqrt(((points[:, None] - nearest) ** 2).sum(2)).min(axis=1)


def test_planned_waypoints_lie_on_the_part_with_its_normals(part, rows):
    points = np.concatenate([s.points for s in rows.segments])
    normals = np.concatenate([s.normals for s in rows.segments])
    # on the part the CAD model describes (the smooth top make_part.py meshed), with its
    # normals
    height, true_normals = top(points)
    assert np.abs(points[:, 2] - height).max() < 0.05e-3
    angle = np.degrees(np.arccos(np.clip((normals * true_normals).sum(1), -1, 1)))
    assert angle.max() < 1.0
    # and within 0.05 mm of the mesh's facets too (they lie up to their sag below it)
    distance, _, _ = nearest_on_facets(part, points)
    assert distance.max() < 0.05e-3


def test_rows_are_spacing_apart_and_keep_off_the_hole(part, rows):
    assert rows.rows == 12
    assert np.allclose(np.diff(rows.row_offsets), 0.005)
    points = np.concatenate([s.points for s in rows.segments])
    # no waypoint over the hole; with a margin, the rows stop that far short of its edge
    off_hole = np.linalg.norm(points[:, :2] - HOLE_CENTRE, axis=1) - HOLE_RADIUS
    assert off_hole.min() > -6e-6  # the mesh's hole: a 192-gon inscribed in the circle
    kept = mesh_raster(part, [0, 0, -1], [1, 0, 0], 0.005, 0.002, margin=0.0025)
    kept_points = np.concatenate([s.points for s in kept.segments])
    off_hole = np.linalg.norm(kept_points[:, :2] - HOLE_CENTRE, axis=1) - HOLE_RADIUS
    assert off_hole.min() > 0.0025 - 0.1e-3
    # neighbouring rows lie 5 mm apart along the part, within 5 %
    offsets = np.asarray(rows.row_offsets)
    row_of = np.argmin(np.abs(points[:, 1][:, None] - offsets[None]), axis=1)
    for r in range(len(offsets) - 1):
        here = points[row_of == r]
        there = points[row_of == r + 1]
        # away from the row's ends, the hole's edge and the plate's corners
        inner = (np.abs(here[:, 0]) < 0.040) & (
            np.linalg.norm(here[:, :2] - HOLE_CENTRE, axis=1) > HOLE_RADIUS + 0.008
        )
        order = np.argsort(there[:, 0])
        gap = distance_to_polyline(here[inner], there[order])
        assert gap.min() > 0.95 * 0.005
        assert gap.max() < 1.05 * 0.005


def test_the_rows_cover_the_worked_region(part, rows):
    from cmffc.control.planning import _boundary_edges, _distance_to_segments, region_faces

    region = region_faces(part, [0, 0, -1], 80.0)
    rng = np.random.default_rng(3)
    faces = np.flatnonzero(region)
    pick = rng.choice(faces, 4000)
    w = rng.dirichlet([1, 1, 1], 4000)
    samples = np.einsum("pk,pkj->pj", w, part.vertices[part.faces[pick]])
    samples, _, _ = part.project(samples)
    # every point of the region within spacing/2 + 0.5 mm of the path
    path = [s.points for s in rows.segments]
    gap = np.min([distance_to_polyline(samples, line) for line in path], axis=0)
    assert gap.max() <= 0.0025 + 0.5e-3
    del _boundary_edges, _distance_to_segments


def test_the_rows_are_a_snake_split_at_the_hole(rows):
    starts = [s.points[0] for s in rows.segments]
    assert len(rows.segments) == 4  # the hole splits rows into pairs of pieces
    first = rows.segments[0].points
    assert first[1, 0] > first[0, 0]  # the first row runs along +x
    # within a segment the rows alternate: successive long runs go the other way
    d = np.diff(first, axis=0)
    runs = np.sign(d[np.abs(d[:, 0]) > 1e-3, 0])
    assert np.count_nonzero(np.diff(runs)) >= 2
    assert all(np.linalg.norm(a - b) > 1e-3 for a, b in itertools.pairwise(starts))


def test_the_outline_runs_margin_inside_each_loop(part):
    outline = mesh_boundary(part, [0, 0, -1], 0.002, margin=0.003)
    assert len(outline.segments) == 2  # the plate's edge, then the hole's
    outer, hole = outline.segments
    assert np.allclose(outer.points[0], outer.points[-1])  # a closed pass
    # the hole's pass keeps 3 mm from the hole's edge
    off = np.linalg.norm(hole.points[:, :2] - HOLE_CENTRE, axis=1) - HOLE_RADIUS
    assert off == pytest.approx(np.full_like(off, 0.003), abs=0.3e-3)
    # the outer pass keeps 3 mm inside the plate's rectangle (±50 mm by ±30 mm)
    inside = np.minimum(0.050 - np.abs(outer.points[:, 0]), 0.030 - np.abs(outer.points[:, 1]))
    assert np.median(inside) == pytest.approx(0.003, abs=0.3e-3)


def test_a_box_top_is_cut_into_even_rows(rng):
    box = trimesh.creation.box(extents=(0.1, 0.06, 0.02))
    top = MeshSurface(box.vertices, box.faces, [0, 0, 0.1], [0, 0, -1], 1e4, 0.0)
    plan = mesh_raster(top, [0, 0, -1], [1, 0, 0], 0.01, 0.002)
    assert plan.rows == 6
    assert len(plan.segments) == 1  # no hole: one snake in contact
    points = plan.segments[0].points
    assert np.allclose(points[:, 2], 0.01)
    assert set(np.round(np.unique(np.round(points[:, 1], 6)), 4)) >= {-0.025, 0.025}


# -- CL data ------------------------------------------------------------------------------


def write(tmp_path: Path, name: str, text: str) -> Path:
    path = tmp_path / name
    path.write_text(text)
    return path


def test_apt_records_are_read_units_rapids_and_feeds_and_others_counted(tmp_path):
    path = write(
        tmp_path,
        "job.cls",
        "PARTNO/TEST\nUNITS/INCHES\nMULTAX/ON\nFEDRAT/60,IPM\nRAPID\n"
        "GOTO/1,2,3,0,0,1\nGOTO/1.1,2,3,$\n0,0,1\nSPINDL/OFF\nRAPID\nGOTO/2,2,3,0,0,1\n"
        "GOTO/2.1,2,3,0,0,1\n$$ a comment\nEND\nGOTO/9,9,9,0,0,1\n",
    )
    cl = read_cl(path)
    assert len(cl.segments) == 2
    np.testing.assert_allclose(cl.segments[0][0][1], np.array([1.1, 2, 3]) * 0.0254)
    assert cl.speeds[0] == pytest.approx(60 * 0.0254 / 60)
    assert cl.skipped == {"PARTNO": 1, "SPINDL": 1}
    assert cl.lines[0] == (6, 7)


def test_a_csv_cl_file_is_read_in_metres_with_segments(tmp_path):
    path = write(
        tmp_path,
        "job.csv",
        "segment,x,y,z,i,j,k\n0,0,0,0,0,0,1\n0,0.01,0,0,0,0,1\n1,0.02,0,0,0,0,1\n"
        "1,0.03,0,0,0,0,1\n",
    )
    cl = read_cl(path)
    assert len(cl.segments) == 2
    np.testing.assert_allclose(cl.segments[1][0][-1], [0.03, 0, 0])


@pytest.mark.parametrize(
    ("text", "message"),
    [
        ("UNITS/MM\nGOTO/1,2\n", r"job\.cls:2: GOTO needs 3 or 6 numbers, got 2"),
        ("MULTAX/ON\nGOTO/1,2,3\n", r"job\.cls:2: GOTO needs 6 numbers, got 3"),
        ("GOTO/1,2,x\n", r"job\.cls:1: GOTO/1,2,x: the values must be numbers"),
        ("GOTO/1,2,3,0,0,2\n", r"job\.cls:1: the tool vector .* has length 2"),
        ("GOTO/1,2,3,0,0,0\n", r"job\.cls:1: the tool vector .* has length 0"),
        ("GOTO/1,nan,3\n", r"job\.cls:1: GOTO/1,nan,3: a value is not a finite number"),
        ("UNITS/FURLONGS\n", r"job\.cls:1: UNITS/FURLONGS: unknown units"),
        ("FEDRAT/100,KNOTS\n", r"job\.cls:1: FEDRAT/100,KNOTS: the unit must be MMPM or IPM"),
        ("GOTO/1,2,3\n", r"job\.cls: no cutting moves"),
        ("12 not a record\n", r"job\.cls:1: '12 not a record' is not an APT record"),
    ],
)
def test_a_bad_cl_record_is_refused_with_the_file_and_line(tmp_path, text, message):
    with pytest.raises(ConfigError, match=message) as caught:
        read_cl(write(tmp_path, "job.cls", text))
    assert "\n" not in str(caught.value)


def test_a_cl_point_off_the_part_is_refused_with_its_line(tmp_path, part):
    top = part.first_hit([0.0, -0.02, 0.1], [0, 0, -1])[0] * 1000
    text = (
        f"UNITS/MM\nGOTO/{top[0]},{top[1]},{top[2]}\nGOTO/{top[0] + 1},{top[1]},{top[2]}\n"
        f"GOTO/{top[0] + 2},{top[1]},{top[2] + 3}\n"
    )
    cl = read_cl(write(tmp_path, "job.cls", text))
    with pytest.raises(ConfigError, match=r"job\.cls:4: the CL point .* is \d\.\d+ mm from it"):
        cl_segments(cl, part, np.eye(3), np.zeros(3), str(tmp_path / "job.cls"))


def test_the_shipped_cl_file_is_what_its_script_writes(tmp_path):
    (tmp_path / "freeform-part.stl").write_bytes((EXAMPLE / "freeform-part.stl").read_bytes())
    done = subprocess.run(
        [sys.executable, str(EXAMPLE / "make_cl.py")], cwd=tmp_path, capture_output=True, text=True
    )
    assert done.returncode == 0, done.stderr
    assert (tmp_path / "freeform-part.cls").read_text() == (
        EXAMPLE / "freeform-part.cls"
    ).read_text()


# -- the job ------------------------------------------------------------------------------


def test_a_job_s_strokes_stop_at_corners_and_take_the_segment_s_speed():
    square = np.array([[0, 0, 0], [0.02, 0, 0], [0.02, 0.02, 0], [0.0, 0.02, 0]])
    up = np.tile([0.0, 0.0, 1.0], (4, 1))
    job = SurfaceJob((SurfaceSegment(square, up, speed=0.01),), speed=0.05, ramp_time=0.2)
    assert len(job.strokes(0)) == 3
    assert job.duration(0) == pytest.approx(3 * (0.02 / 0.01 + 0.2))
    # at each corner the tool is at rest
    t = 0.02 / 0.01 + 0.2
    point, _, _, speed, _, _ = job.at(0, t)
    np.testing.assert_allclose(point, square[1], atol=1e-12)
    assert speed == pytest.approx(0.0, abs=1e-12)


def test_a_feed_per_waypoint_sets_the_cruise_speed_of_each_step():
    line = np.array([[0.0, 0, 0], [0.01, 0, 0], [0.02, 0, 0], [0.03, 0, 0]])
    up = np.tile([0.0, 0.0, 1.0], (4, 1))
    feeds = np.array([0.01, 0.01, 0.03, 0.03])  # steps at 0.01, 0.02 and 0.03 m/s
    job = SurfaceJob((SurfaceSegment(line, up, feeds=feeds),), speed=0.02, ramp_time=0.1)
    plain = SurfaceJob((SurfaceSegment(line, up),), speed=0.02, ramp_time=0.1)
    # cruise time: each 10-mm step at its mean feed, plus the ramp (as the plain stroke's)
    expected = 0.01 / 0.01 + 0.01 / 0.02 + 0.01 / 0.03 + 0.1
    assert job.duration(0) == pytest.approx(expected, rel=1e-12)
    assert plain.duration(0) == pytest.approx(0.03 / 0.02 + 0.1, rel=1e-12)
    # in the middle of each step the tool moves at that step's feed
    t, found = 0.0, []
    for target in (0.005, 0.015, 0.025):
        while job.at(0, t)[0][0] < target:
            t += 1e-4
        found.append(job.at(0, t)[3])
    assert found == pytest.approx([0.01, 0.02, 0.03], rel=1e-9)
    # the point moves continuously along the line, its speed the derivative of its place
    times = np.linspace(0.0, job.duration(0), 4001)
    x = np.array([job.at(0, tt)[0][0] for tt in times])
    speed = np.array([job.at(0, tt)[3] for tt in times])
    assert np.all(np.diff(x) >= -1e-15)
    numeric = np.gradient(x, times)
    # away from the steps' ends, where the feed changes (the speed steps there)
    inner = (np.abs(x - 0.01) > 1e-4) & (np.abs(x - 0.02) > 1e-4)
    inner[[0, -1]] = False
    assert np.max(np.abs(numeric[inner] - speed[inner])) < 1e-3 * 0.03
    with pytest.raises(ConfigError, match="one finite speed > 0"):
        SurfaceSegment(line, up, feeds=np.array([0.01, 0.0, 0.01, 0.01]))


def test_the_shipped_cad_job_works_every_segment_to_the_polishing_targets():
    from cmffc.scenario import build, load

    spec, folder = load(EXAMPLE / "polish-freeform-ur5.toml")
    built = build(spec, folder)
    result = built.run()
    segments = built.job_summary(result)
    # with its margin the rows go round the hole in contact: one segment
    assert len(segments) == len(built.supervisor.job.segments) == 1
    bound = built.first_impact()
    assert bound is not None
    for s in segments:
        assert s.path.force_rms_error <= 0.03 * 10.0
        assert s.contact_losses == 0
        assert s.contact_peak <= bound.bound
        assert s.path.tool_angle_error_max_deg <= 2.0
    assert result.summary().contact_losses == 0
    # the segment column: -1 in the air, the segment's index while it is worked
    assert set(np.unique(result.segment)) == {-1, 0}
    assert "segment" in result.columns()
    # the job ends within the scenario's duration
    assert built.supervisor.estimated_duration() < spec.simulation.duration
    # what it removes (its [process]), per vertex of the part: Preston's volume, and the
    # map's evenness over the region
    from cmffc.scenario.removal import process_of, removal_of

    columns = result.columns()
    removed = removal_of(spec, built.plane, columns)
    assert removed is not None
    process = process_of(spec)
    assert len(removed.depth) >= len(built.plane.vertices)  # split at the sharp edges
    volume = removed.summary().removed_volume
    t = columns["t"]
    position = np.stack([columns[f"actual_{a}"] for a in "xyz"], axis=1)
    velocity = np.gradient(position, t, axis=0)
    dt = np.diff(t, append=t[-1] + (t[-1] - t[-2]))
    # Preston's volume k_p F v̄_rel Δt of each sample, v̄_rel the mean relative speed over
    # the part of the pad that lies on the part: on 60 samples, by a polar quadrature of
    # the pad whose points are kept where they land on the part's top
    contact = np.flatnonzero(columns["contact_force"] > process.contact_threshold)
    picked = np.random.default_rng(7).choice(len(contact), 60, replace=False)
    a = process.pad_radius
    r = (np.arange(24) + 0.5) / 24 * a
    theta = 2 * np.pi * (np.arange(48) + 0.5) / 48
    rr, tt = (g.ravel() for g in np.meshgrid(r, theta, indexing="ij"))
    expected = 0.0
    for m in picked:
        k = contact[m]
        foot = removed.track[m]
        n = built.plane.surface_normal(position[k])
        v = velocity[k] - (velocity[k] @ n) * n
        a1 = np.cross(n, [1.0, 0.0, 0.0])
        a1 /= np.linalg.norm(a1)
        a2 = np.cross(n, a1)
        offsets = (rr * np.cos(tt))[:, None] * a1 + (rr * np.sin(tt))[:, None] * a2
        landed, normals, faces = built.plane.project(foot + offsets)
        on = (
            (faces >= 0)
            & (normals @ n > 0.5)
            & (np.linalg.norm(landed - foot - offsets, axis=1) < 1e-3)
        )
        speed = np.linalg.norm(v + process.spindle_speed * np.cross(n, offsets), axis=1)
        mean = float(np.sum((rr * speed)[on]) / np.sum(rr[on]))
        expected += process.preston * columns["contact_force"][k] * mean * dt[k]
    assert np.sum(removed.track_volume[picked]) == pytest.approx(expected, rel=0.01)
    assert volume == pytest.approx(np.sum(removed.track_volume), rel=1e-9)
    summary = removed.summary()
    assert summary.coverage_percent > 90.0
    assert 0.0 < summary.removal_std_percent < 200.0


def test_rows_cut_at_the_hole_go_round_it_at_the_margin_or_lift_over_it(part):
    margin = 0.0025
    around = mesh_raster(part, [0, 0, -1], [1, 0, 0], 0.005, 0.002, margin=margin)
    lifted = mesh_raster(
        part, [0, 0, -1], [1, 0, 0], 0.005, 0.002, margin=margin, around_holes=False
    )
    assert len(around.segments) == 1 < len(lifted.segments)
    points = np.concatenate([s.points for s in around.segments])
    off_hole = np.linalg.norm(points[:, :2] - HOLE_CENTRE, axis=1) - HOLE_RADIUS
    assert off_hole.min() > margin - 0.1e-3  # round the hole, never nearer than the margin
    assert np.count_nonzero(off_hole < margin + 0.3e-3) > 20  # and along it
    # waypoints on the part, a point_spacing apart at most, normals as the CAD part's
    height, true_normals = top(points)
    assert np.abs(points[:, 2] - height).max() < 0.05e-3
    normals = np.concatenate([s.normals for s in around.segments])
    angle = np.degrees(np.arccos(np.clip((normals * true_normals).sum(1), -1, 1)))
    assert angle.max() < 1.0
    steps = np.linalg.norm(np.diff(points, axis=0), axis=1)
    assert steps.max() <= 0.002 + 1e-9
    # every point of the region within spacing/2 + 0.5 mm of the path: the band along the
    # hole that a lifted row leaves is worked (inside the margin from the edges)
    from cmffc.control.planning import _boundary_edges, _distance_to_segments, region_faces

    region = region_faces(part, [0, 0, -1], 80.0)
    rng = np.random.default_rng(5)
    pick = rng.choice(np.flatnonzero(region), 6000)
    w = rng.dirichlet([1, 1, 1], 6000)
    samples, _, _ = part.project(np.einsum("pk,pkj->pj", w, part.vertices[part.faces[pick]]))
    inside = _distance_to_segments(samples, _boundary_edges(part, region)) >= margin
    samples = samples[inside]

    def gap(plan):
        lines = [s.points for s in plan.segments]
        return np.min([distance_to_polyline(samples, line) for line in lines], axis=0)

    assert gap(around).max() <= 0.0025 + 0.5e-3
    assert gap(lifted).max() > 0.0025 + 0.5e-3  # lifting over the hole leaves a gap by it


@pytest.mark.slow  # the slower tier: 75 s of simulated job on the PUMA560
def test_the_puma560_works_the_cad_part_on_its_side():
    from cmffc.scenario import build, load

    spec, folder = load(EXAMPLE / "polish-freeform-puma560.toml")
    built = build(spec, folder)
    result = built.run()
    for s in built.job_summary(result):
        assert s.path.force_rms_error <= 0.03 * 10.0
        assert s.contact_losses == 0


def test_a_waypoint_out_of_reach_is_refused_before_the_run_naming_it(tmp_path):
    from cmffc.scenario import build, load

    long = trimesh.creation.box(extents=(1.6, 0.1, 0.02))  # 1.6 m: past the UR5's reach
    long.export(tmp_path / "long.stl")
    text = (EXAMPLE / "polish-freeform-ur5.toml").read_text()
    text = text.replace('file = "freeform-part.stl"', f'file = "{tmp_path / "long.stl"}"')
    text = text.replace('units = "mm"', 'units = "m"')
    text = text.replace(
        "position = [0.4869, 0.10915, 0.4039]", "position = [0.4869, 0.10915, 0.4019]"
    )
    # a few rows and waypoints: an unreached waypoint costs every Newton step
    text = text.replace("spacing = 0.005 ", "spacing = 0.04 ").replace(
        "point_spacing = 0.002 ", "point_spacing = 0.02 "
    )
    scenario = write(tmp_path, "far.toml", text)
    spec, folder = load(scenario)
    with pytest.raises(ConfigError, match=r"the arm does not reach waypoint \d+ of segment 0 at"):
        build(spec, folder)
    done = subprocess.run(
        [sys.executable, "-m", "cmffc.cli", "plan", str(scenario), "--out", str(tmp_path / "p")],
        capture_output=True,
        text=True,
    )
    assert done.returncode == 0, done.stderr
    assert "is out of reach; cmffc simulate refuses the job" in done.stdout
    assert (tmp_path / "p" / "polish-freeform-ur5_path.csv").is_file()


def test_a_bad_cl_file_is_one_line_from_cmffc_plan_and_simulate(tmp_path):
    text = (EXAMPLE / "polish-freeform-cl-ur5.toml").read_text()
    text = text.replace('file = "freeform-part.cls"', 'file = "bad.cls"').replace(
        'file = "freeform-part.stl"', f'file = "{EXAMPLE / "freeform-part.stl"}"'
    )
    write(tmp_path, "bad.cls", "UNITS/MM\nMULTAX/ON\nGOTO/1,2,3,0,0\n")
    scenario = write(tmp_path, "job.toml", text)
    for command in ("plan", "simulate"):
        done = subprocess.run(
            [
                sys.executable,
                "-m",
                "cmffc.cli",
                command,
                str(scenario),
                "--out",
                str(tmp_path / command),
            ],
            capture_output=True,
            text=True,
        )
        assert done.returncode == 2, done.stdout + done.stderr
        assert "Traceback" not in done.stderr
        assert "bad.cls:3: GOTO needs 6 numbers, got 5" in done.stderr
        assert len(done.stderr.strip().splitlines()) == 1


def test_a_job_s_lead_angle_leans_in_over_each_stroke_s_ramp_and_back_out():
    line = np.array([[0, 0, 0], [0.05, 0, 0.0]])
    up = np.tile([0.0, 0.0, 1.0], (2, 1))
    tilt = np.radians(10.0)
    job = SurfaceJob((SurfaceSegment(line, up),), speed=0.05, ramp_time=0.2, tilt=tilt)
    total = job.duration(0)
    leans = [job.at(0, t)[5] for t in (0.0, 0.1, 0.2, 0.5 * total, total - 0.1, total)]
    assert leans[0] == pytest.approx(0.0, abs=1e-12)
    assert leans[-1] == pytest.approx(0.0, abs=1e-12)
    assert leans[3] == pytest.approx(tilt)
    assert 0.0 < leans[1] < tilt
    assert leans[2] == pytest.approx(tilt)
    assert leans[4] == pytest.approx(leans[1])
