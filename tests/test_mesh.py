"""A part from CAD: a triangle mesh read as a smooth surface, and a mesh file's checks."""

from __future__ import annotations

import struct
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from cmffc.exceptions import ConfigError
from cmffc.world.mesh import MAX_FACES, MeshSurface, load_mesh
from cmffc.world.surfaces import Sphere

trimesh = pytest.importorskip("trimesh")

SHIPPED = Path(__file__).parents[1] / "src" / "cmffc" / "scenario" / "shipped"
R = 0.25
CENTRE = np.array([0.1, -0.2, 0.3])


@pytest.fixture(scope="module")
def ball():
    """An icosphere of 20,480 faces (edges of 9.4 mm) on a sphere of R = 0.25 m."""
    ico = trimesh.creation.icosphere(subdivisions=5, radius=R)
    mesh = MeshSurface(
        ico.vertices + CENTRE, ico.faces, CENTRE + np.array([0, 0, 0.4]), [0, 0, -1], 1e4, 1e2
    )
    return mesh, Sphere(CENTRE, R, [0, 0, 1], 1e4, 1e2)


def near_surface(rng, count: int, spread: float = 2e-3) -> np.ndarray:
    d = rng.normal(size=(count, 3))
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    return CENTRE + d * (R + rng.uniform(-spread, spread, count))[:, None]


def test_a_faceted_sphere_has_the_spheres_depth_and_normal_not_its_facets(ball, rng):
    mesh, sphere = ball
    points = near_surface(rng, 1500)
    depth = np.array([mesh.penetration(p) - sphere.penetration(p) for p in points])
    angle = np.array(
        [np.arccos(min(1.0, mesh.surface_normal(p) @ sphere.surface_normal(p))) for p in points]
    )
    # the facets of this mesh sag up to 60 µm inside the sphere; the smooth surface is
    # within the sag's square over R of it (nanometres)
    centroids = mesh.vertices[mesh.faces].mean(axis=1)
    sag = R - np.linalg.norm(centroids - CENTRE, axis=1)
    assert sag.max() > 50e-6  # the facets themselves lie far inside
    on_centroids = np.array([mesh.penetration(c) - sphere.penetration(c) for c in centroids[:500]])
    assert np.abs(on_centroids).max() < 0.1e-6
    assert np.abs(depth).max() < 0.1e-6
    assert np.degrees(angle).max() < 0.01


def test_the_normal_is_minus_the_gradient_of_the_depth_by_finite_differences(ball, rng):
    mesh, _ = ball
    h = 1e-6
    for p in near_surface(rng, 40, 1e-3):
        gradient = np.array(
            [
                (mesh.penetration(p + h * e) - mesh.penetration(p - h * e)) / (2 * h)
                for e in np.eye(3)
            ]
        )
        np.testing.assert_allclose(-gradient, mesh.surface_normal(p), atol=2e-3)


def test_the_curvatures_of_a_faceted_sphere_are_one_over_its_radius(ball, rng):
    mesh, _ = ball
    for p in near_surface(rng, 20, 1e-4):
        # Max's vertex normals are radial on a sphere, so κ_ij = L²/(2R) exactly (with
        # angle weights they were 1e-3 rad off, and the curvature 5.6 % off)
        np.testing.assert_allclose(mesh.curvatures(p), (1 / R, 1 / R), rtol=1e-6)


def test_a_box_keeps_its_sharp_edges_and_flat_faces():
    box = trimesh.creation.box(extents=(0.2, 0.1, 0.05))
    part = MeshSurface(box.vertices, box.faces, [0.03, 0.01, 0.5], [0, 0, -1], 1e4, 0.0)
    np.testing.assert_allclose(part.point, [0.03, 0.01, 0.025], atol=1e-12)
    # a point 1 mm in, 0.5 mm from the long edge: the top face's depth and normal exactly
    inside = np.array([0.03, 0.0495, 0.024])
    assert part.penetration(inside) == pytest.approx(1e-3, abs=1e-12)
    np.testing.assert_allclose(part.surface_normal(inside), [0, 0, 1], atol=1e-12)
    assert part.curvatures(inside) == pytest.approx((0.0, 0.0), abs=1e-9)
    # just outside that edge, diagonally: no contact
    assert part.penetration(np.array([0.03, 0.0505, 0.0255])) < 0.0


def test_an_open_part_ends_at_its_border(rng):
    grid = trimesh.creation.box(extents=(0.1, 0.1, 0.01))
    top = grid.faces[grid.face_normals[:, 2] > 0.9]  # the top square only: an open sheet
    sheet = MeshSurface(grid.vertices, top, [0, 0, 0.3], [0, 0, -1], 1e4, 0.0)
    assert sheet.penetration(np.array([0.0, 0.0, 0.004])) == pytest.approx(1e-3)
    assert sheet.penetration(np.array([0.08, 0.0, 0.004])) == -np.inf
    assert sheet.normal_force(np.array([0.08, 0.0, 0.004]), np.zeros(3)) == 0.0


def test_an_approach_that_misses_the_part_is_refused_saying_where_it_passes():
    box = trimesh.creation.box(extents=(0.1, 0.1, 0.1))
    with pytest.raises(
        ConfigError,
        match=r"misses the part: it passes 158\.1 mm from it at nearest \(vertex \[0\.05, ",
    ):
        MeshSurface(box.vertices, box.faces, [0.2, 0, 0.5], [0, 0, -1], 1e4, 0.0, name="the part")


def test_a_stroke_follows_the_great_circle_on_the_faceted_sphere(ball):
    mesh, sphere = ball
    start = sphere.point - 1e-3 * sphere.normal
    for distance in (0.05, 0.2):
        p, turn = mesh.along(start, np.array([1.0, 0, 0]), distance)
        q, expected = sphere.along(start, np.array([1.0, 0, 0]), distance)
        assert np.linalg.norm(p - q) < 20e-6
        angle = np.degrees(np.arccos(np.clip((np.trace(turn.T @ expected) - 1) / 2, -1, 1)))
        assert angle < 0.05


def write_binary_stl(path: Path, triangles: np.ndarray, count: int | None = None) -> None:
    body = b"".join(
        struct.pack("<12fH", 0, 0, 0, *t.ravel().tolist(), 0) for t in np.asarray(triangles)
    )
    path.write_bytes(
        b"\0" * 80 + struct.pack("<I", len(triangles) if count is None else count) + body
    )


def tetra_triangles(scale: float = 0.1) -> np.ndarray:
    v = scale * np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1.0]])
    return v[[[0, 2, 1], [0, 1, 3], [0, 3, 2], [1, 2, 3]]]


def test_a_part_is_read_from_stl_obj_and_ply_and_scaled_from_its_units(tmp_path):
    box = trimesh.creation.box(extents=(200.0, 100.0, 50.0))  # in mm, as CAD writes it
    for suffix in ("stl", "obj", "ply"):
        box.export(tmp_path / f"part.{suffix}")
        read = load_mesh(tmp_path / f"part.{suffix}", "mm")
        np.testing.assert_allclose(np.ptp(read.vertices, axis=0), [0.2, 0.1, 0.05])
        assert len(read.faces) == 12
        assert read.notes == ()
    box.export(tmp_path / "ascii.stl", file_type="stl_ascii")
    assert len(load_mesh(tmp_path / "ascii.stl", "mm").faces) == 12
    trimesh.creation.box(extents=(8.0, 4.0, 2.0)).export(tmp_path / "inch.stl")
    inch = load_mesh(tmp_path / "inch.stl", "inch")
    np.testing.assert_allclose(np.ptp(inch.vertices, axis=0), [0.2032, 0.1016, 0.0508])


@pytest.mark.parametrize(
    ("name", "content", "units", "message"),
    [
        ("missing.stl", None, "m", r"missing\.stl' does not exist"),
        ("empty.stl", b"", "m", r"empty\.stl' is empty"),
        ("random.stl", bytes(range(256)) * 7, "m", r"random\.stl'.*truncated or not an STL"),
        ("short.stl", b"\0" * 40, "m", r"short\.stl'.*too short for an STL"),
        ("points.ply", "points", "m", r"points\.ply'.*no triangles"),
        ("part.step", b"ISO-10303-21;", "m", r"part\.step'.*\.stl, \.obj or \.ply"),
        (
            "garbage.obj",
            b"\xff\xfe\x00 not an obj",
            "m",
            r"garbage\.obj'.*no triangles|not a readable",
        ),
    ],
)
def test_a_bad_part_file_is_one_line_naming_it(tmp_path, name, content, units, message):
    path = tmp_path / name
    if content == "points":
        trimesh.PointCloud(np.random.default_rng(0).random((20, 3))).export(path)
    elif content is not None:
        path.write_bytes(content)
    with pytest.raises(ConfigError, match=message) as caught:
        load_mesh(path, units)
    assert "\n" not in str(caught.value)


def test_a_truncated_stl_is_refused_though_trimesh_reads_it_quietly(tmp_path):
    path = tmp_path / "cut.stl"
    write_binary_stl(path, tetra_triangles())
    path.write_bytes(path.read_bytes()[:-30])  # the last facet cut
    with pytest.raises(ConfigError, match=r"header says 4 faces \(284 bytes\), the file has 254"):
        load_mesh(path)


def test_nan_coordinates_are_refused_not_dropped(tmp_path):
    triangles = tetra_triangles()
    triangles[2, 1, 0] = np.nan
    path = tmp_path / "nan.stl"
    write_binary_stl(path, triangles)
    with pytest.raises(ConfigError, match=r"nan\.stl'.*not a number"):
        load_mesh(path)


def test_a_degenerate_face_is_refused_with_its_index(tmp_path):
    triangles = np.concatenate([tetra_triangles(), tetra_triangles()[:1] * [1, 1, 0]])
    triangles[4] = [[0, 0, 0], [0.05, 0, 0], [0.1, 0, 0]]  # three points on a line
    path = tmp_path / "flat.stl"
    write_binary_stl(path, triangles)
    with pytest.raises(ConfigError, match=r"1 of 5 faces are degenerate .*face 4"):
        load_mesh(path)


def test_inward_normals_are_turned_and_said(tmp_path):
    path = tmp_path / "inside-out.stl"
    write_binary_stl(path, tetra_triangles()[:, ::-1])  # every face wound backwards
    read = load_mesh(path)
    assert any("pointed inwards; turned outwards" in note for note in read.notes)
    tm = trimesh.Trimesh(read.vertices, read.faces)
    assert tm.volume > 0


def test_a_part_of_the_wrong_units_is_refused_with_a_guess(tmp_path):
    path = tmp_path / "big.stl"
    write_binary_stl(path, tetra_triangles(1200.0))  # a 1.2-m part written in mm
    with pytest.raises(ConfigError, match=r"1200 m across with units = 'm'.*units = 'mm'\?"):
        load_mesh(path, "m")
    assert np.ptp(load_mesh(path, "mm").vertices, axis=0).max() == pytest.approx(1.2)


def test_a_mesh_too_large_to_load_is_refused_before_it_is_read(tmp_path):
    path = tmp_path / "huge.stl"
    write_binary_stl(path, tetra_triangles(), count=MAX_FACES + 1)
    with path.open("r+b") as f:  # a sparse file of the size its header says: 250 MB
        f.truncate(84 + 50 * (MAX_FACES + 1))
    with pytest.raises(ConfigError, match=rf"{MAX_FACES + 1} faces; the most cmffc loads"):
        load_mesh(path)


def test_unknown_units_are_refused():
    with pytest.raises(ConfigError, match=r"object.units = 'cm'; use one of m, mm, inch"):
        load_mesh("part.stl", "cm")


# -- the sphere job on a mesh -----------------------------------------------------------


def sphere_and_mesh_jobs(tmp_path: Path, plant: str):
    from cmffc.scenario import build, load

    spec, folder = load(SHIPPED / "polish-sphere-ur5.toml")
    spec = spec.replace({"simulation.plant": plant})
    analytic = build(spec, folder)
    ico = trimesh.creation.icosphere(subdivisions=6, radius=250.0)  # 81,920 faces, in mm
    ico.export(tmp_path / "ball.stl")
    mesh_spec = spec.replace(
        {
            "object.shape": "mesh",
            "object.file": str(tmp_path / "ball.stl"),
            "object.units": "mm",
            "object.position": analytic.plane.center.tolist(),
        }
    )
    return analytic, build(mesh_spec, folder)


def compare(analytic, meshed):
    a, m = analytic.run(), meshed.run()
    force_rms = float(np.sqrt(np.mean((a.contact_force - m.contact_force) ** 2)))
    stroke = float(np.max(np.linalg.norm(a.position - m.position, axis=1)))
    za = np.array([analytic.robot.pose(q)[:3, 2] for q in a.q[::5]])
    zm = np.array([meshed.robot.pose(q)[:3, 2] for q in m.q[::5]])
    angle = float(np.degrees(np.arccos(np.clip(np.sum(za * zm, axis=1), -1, 1))).max())
    return force_rms / a.desired_force, stroke, angle, m


def test_the_sphere_job_on_an_icosphere_gives_the_analytic_spheres_run(tmp_path):
    analytic, meshed = sphere_and_mesh_jobs(tmp_path, "pinocchio")
    np.testing.assert_allclose(meshed.plane.point, analytic.plane.point, atol=1e-6)
    force, stroke, angle, run = compare(analytic, meshed)
    assert force <= 0.01  # of Fd, RMS
    assert stroke <= 0.5e-3
    assert angle <= 0.5
    assert run.summary().contact_losses == 0


def test_on_mujoco_the_icosphere_job_gives_the_analytic_spheres_run(tmp_path):
    # the part as a tangent patch under the tool (simulation.mujoco_mesh = "patch"),
    # against the same job on MuJoCo's own sphere geom
    pytest.importorskip("mujoco")
    analytic, meshed = sphere_and_mesh_jobs(tmp_path, "mujoco")
    assert meshed.settings.mujoco_mesh == "patch"  # the default
    force, stroke, angle, run = compare(analytic, meshed)
    assert force <= 0.01  # of Fd, RMS (measured: 0.05 %)
    assert stroke <= 0.5e-3
    assert angle <= 0.5
    assert run.summary().contact_losses == 0


@pytest.mark.slow  # the slower tier: resampling the part into an hfield takes ~8 s
def test_on_mujoco_the_icosphere_as_an_hfield_presses_and_strokes_as_the_sphere_but_spikes(
    tmp_path,
):
    import dataclasses

    pytest.importorskip("mujoco")
    analytic, meshed = sphere_and_mesh_jobs(tmp_path, "mujoco")
    meshed = dataclasses.replace(
        meshed, settings=dataclasses.replace(meshed.settings, mujoco_mesh="hfield")
    )
    force, stroke, angle, run = compare(analytic, meshed)
    # the stroke and the tool's angle are the sphere's, and the force at rest after it.
    # The force trace is not: MuJoCo collides the tool with the hfield's triangles prism
    # by prism, and the force spikes where the tool crosses their edges, as on a scanned
    # part (docs/plants.md). Measured: 5.2 % of Fd RMS against MuJoCo's own sphere, with
    # contact losses, where the patch gives 0.05 %; the test holds what the hfield allows.
    assert stroke <= 0.5e-3
    assert angle <= 0.5
    assert run.contact_force[-1] == pytest.approx(analytic.run().contact_force[-1], rel=0.01)
    assert force > 0.01  # when MuJoCo's hfield stops spiking, this says so


def test_the_mujoco_patch_lies_on_the_tangent_plane_under_the_tool_and_leaves_past_the_border():
    from cmffc.exceptions import ConfigError
    from cmffc.scenario import build, load
    from cmffc.sim.mujoco import PATCH_HALF, TOOL_RADIUS, patch_pose

    example = Path(__file__).parents[1] / "examples" / "mesh" / "polish-freeform-ur5.toml"
    spec, folder = load(example)
    part = build(spec, folder).plane
    body = part.point
    rng = np.random.default_rng(3)
    checked, over = 0, None
    while checked < 20 or over is None:
        above = np.array([0.4869, 0.10915, 0.5]) + np.r_[rng.uniform(-0.03, 0.03, 2), 0.0]
        try:
            tool = part.first_hit(above, [0, 0, -1.0])[0]
        except ConfigError:  # the line misses the part: over the hole or off it
            over = np.array([above[0], above[1], 0.4119])
            continue
        tool = tool + rng.uniform(-2e-3, 2e-3) * part.surface_normal(tool)
        checked += 1
        centre, quat = patch_pose(part, tool, body, TOOL_RADIUS)
        w, x, y, z = quat
        top_normal = np.array([2 * (x * z + w * y), 2 * (y * z - w * x), 1 - 2 * (x * x + y * y)])
        np.testing.assert_allclose(top_normal, part.surface_normal(tool), atol=1e-12)
        # the box's top face lies one tool radius under the smooth surface: the tool
        # sphere's centre is one radius less the part's depth above it
        top = body + centre + PATCH_HALF[2] * top_normal
        gap = float((tool - top) @ top_normal)
        assert gap == pytest.approx(TOOL_RADIUS - part.penetration(tool), abs=1e-9)
    # over the hole the surface's point under the tool is on the hole's rim, outside
    # it: the patch's face stays more than a tool radius away, so there is no contact
    centre, quat = patch_pose(part, over, body, TOOL_RADIUS)
    assert part.penetration(over) < 0.0
    w, x, y, z = quat
    top_normal = np.array([2 * (x * z + w * y), 2 * (y * z - w * x), 1 - 2 * (x * x + y * y)])
    assert (over - (body + centre + PATCH_HALF[2] * top_normal)) @ top_normal > TOOL_RADIUS


def test_past_an_open_border_the_mujoco_patch_is_put_out_of_reach():
    from cmffc.sim.mujoco import TOOL_RADIUS, patch_pose

    class Past:  # a surface with no point under the tool (MeshSurface's δ = −inf)
        normal = np.array([0.0, 0.0, 1.0])

        def penetration(self, position):
            return -np.inf

        def surface_normal(self, position):
            return self.normal

    centre, _ = patch_pose(Past(), np.zeros(3), np.zeros(3), TOOL_RADIUS)  # type: ignore[arg-type]
    assert np.linalg.norm(centre) >= 0.9


def test_a_bad_mujoco_mesh_setting_is_refused_naming_it():
    from cmffc.exceptions import ConfigError
    from cmffc.sim.loop import Settings

    with pytest.raises(ConfigError, match="mujoco_mesh = 'sdf'; it must be one of patch, hfield"):
        Settings(mujoco_mesh="sdf")


def test_a_bad_part_in_a_scenario_is_one_line_from_the_cli(tmp_path):
    text = (SHIPPED / "polish-sphere-ur5.toml").read_text()
    text = text.replace(
        'shape = "sphere"\nradius = 0.25             # m; its centre lies on the approach line\n'
        "distance = 0.02\n",
        'shape = "mesh"\nfile = "nowhere.stl"\nunits = "mm"\n',
    )
    scenario = tmp_path / "part.toml"
    scenario.write_text(text)
    done = subprocess.run(
        [
            sys.executable,
            "-m",
            "cmffc.cli",
            "simulate",
            str(scenario),
            "--out",
            str(tmp_path / "out"),
        ],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert done.returncode == 2
    assert "Traceback" not in done.stderr
    assert "nowhere.stl' does not exist" in done.stderr


def test_mujoco_s_hfield_of_a_mesh_part_lies_where_the_part_does_not_mirrored():
    # MuJoCo's hfield rows run from +y down; a part that is not symmetric across the
    # grid (the plate's hole is off its middle) shows a mirrored grid at once
    mujoco = pytest.importorskip("mujoco")
    from cmffc.scenario import build, load
    from cmffc.sim.mujoco import TOOL_RADIUS, MujocoModel

    example = Path(__file__).parents[1] / "examples" / "mesh" / "polish-freeform-ur5.toml"
    spec, folder = load(example)
    built = build(spec, folder)
    part = built.plane
    model = MujocoModel(built.robot, part, timestep=1e-4, mesh="hfield")
    m, d = model.model, model.data
    mujoco.mj_forward(m, d)
    part_geom = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, "part")
    hit = np.zeros(1, np.int32)
    down = -part.normal
    for file_xy in ([30.0, 20.0], [-30.0, 20.0], [30.0, -20.0], [10.0, 25.0], [10.0, -1.0]):
        on = part.first_hit(
            np.array([0.4869 + file_xy[0] / 1e3, 0.10915 + file_xy[1] / 1e3, 0.5]), [0, 0, -1.0]
        )[0]
        start = on - 0.02 * down
        distance = mujoco.mj_ray(m, d, start, down, None, 1, -1, hit)
        assert hit[0] == part_geom
        # the hfield is the part's inner offset by the tool's radius (1 mm), sampled at 1 mm
        depth = part.penetration(start + distance * down)
        assert depth == pytest.approx(TOOL_RADIUS, abs=0.1e-3), file_xy
