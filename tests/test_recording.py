"""3-D recordings (cmffc[viz]) read back with rerun's own reader."""

from __future__ import annotations

import itertools
import subprocess
import sys

import numpy as np
import pytest

rerun = pytest.importorskip("rerun", reason="recordings need cmffc[viz]")
from rerun.chunk import RrdReader  # noqa: E402

CLI = [sys.executable, "-m", "cmffc.cli"]


def columns(path, entity: str) -> dict[str, np.ndarray]:
    """An entity's time [s] and component columns, every chunk of it, in time order."""
    found: dict[str, list] = {}
    for chunk in RrdReader(path).stream():
        if chunk.entity_path != entity or chunk.is_static:
            continue
        batch = chunk.to_record_batch()
        for name in batch.schema.names:
            if name == "rerun.controls.RowId":
                continue
            values = batch.column(name).to_pylist()
            if name == "time":
                values = [v.total_seconds() for v in values]
            found.setdefault(name, []).extend(values)
    order = np.argsort(found["time"], kind="stable")
    return {k: [v[i] for i in order] for k, v in found.items()}


def static_components(path, entity: str) -> set[str]:
    names: set[str] = set()
    for chunk in RrdReader(path).stream():
        if chunk.entity_path == entity and chunk.is_static:
            names |= set(chunk.to_record_batch().schema.names)
    return names


@pytest.fixture(scope="module")
def sphere_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("sphere")
    rrd = out / "sphere.rrd"
    done = subprocess.run(
        [*CLI, "simulate", "polish-sphere-ur5", "--out", str(out / "run"), "--rerun", str(rrd)],
        capture_output=True, text=True, timeout=600,
    )  # fmt: skip
    assert done.returncode == 0, done.stdout + done.stderr
    csv = np.genfromtxt(out / "run" / "polish-sphere-ur5.csv", delimiter=",", names=True)
    return rrd, csv


def test_the_contact_force_series_holds_the_csv_s_values_at_its_samples(sphere_run):
    rrd, csv = sphere_run
    series = columns(rrd, "/plots/force/contact")
    t = np.array(series["time"])
    f = np.array([v[0] for v in series["Scalars:scalars"]])
    np.testing.assert_allclose(t, csv["t"], atol=1e-9)
    np.testing.assert_allclose(f, csv["contact_force"], rtol=1e-9, atol=1e-12)


def test_the_links_move_under_the_model_s_names_with_their_meshes(sphere_run):
    rrd, _ = sphere_run
    for link in ("upper_arm_link", "forearm_link", "wrist_1_link", "wrist_3_link"):
        moving = columns(rrd, f"/world/arm/{link}")
        p = np.array([v[0] for v in moving["Transform3D:translation"]])
        r = np.array([v[0] for v in moving["Transform3D:mat3x3"]])
        assert p.shape == (1875, 3)
        # it moves with the stroke (a stroke in the arm's plane: the base joint rests)
        assert max(np.ptp(r, axis=0).max(), np.ptp(p, axis=0).max() / 0.1) > 0.01
        assert "Asset3D:blob" in static_components(rrd, f"/world/arm/{link}/mesh0")


def test_the_force_arrow_is_the_logged_force_along_the_normal_while_touching(sphere_run):
    rrd, csv = sphere_run
    arrows = columns(rrd, "/world/contact/force")
    touching = csv["contact_force"] > 0
    drawn = np.array([len(v) == 1 for v in arrows["Arrows3D:vectors"]])
    np.testing.assert_array_equal(drawn, touching)
    vectors = [v[0] for v, d in zip(arrows["Arrows3D:vectors"], drawn, strict=True) if d]
    lengths = np.linalg.norm(np.array(vectors), axis=1)
    np.testing.assert_allclose(lengths, 0.01 * csv["contact_force"][touching], rtol=1e-5)


def test_a_mesh_job_s_recording_shows_the_part_s_mesh_and_the_planned_path(tmp_path):
    from pathlib import Path

    pytest.importorskip("trimesh")
    from cmffc.analysis.recording import record
    from cmffc.scenario import build, load

    example = Path(__file__).parents[1] / "examples" / "mesh" / "polish-freeform-cl-ur5.toml"
    spec, folder = load(example)
    built = build(spec.replace({"simulation.duration": 3.0}), folder)
    result = built.run()
    segments = [s.points for s in built.supervisor.job.segments]
    rrd = record(result, built.robot, built.plane, tmp_path / "job.rrd", planned=segments)
    mesh = {}
    strips = None
    for chunk in RrdReader(rrd).stream():
        batch = chunk.to_record_batch()
        if chunk.entity_path == "/world/object" and chunk.is_static:
            for name in batch.schema.names:
                mesh[name] = batch.column(name).to_pylist()
        if chunk.entity_path == "/world/path/planned" and chunk.is_static:
            strips = batch.column("LineStrips3D:strips").to_pylist()[0]
    vertices = np.array(mesh["Mesh3D:vertex_positions"][0])
    np.testing.assert_allclose(vertices, built.plane.vertices, rtol=1e-6, atol=1e-9)
    assert len(mesh["Mesh3D:triangle_indices"][0]) == len(built.plane.faces)
    assert strips is not None
    assert len(strips) == len(segments)
    np.testing.assert_allclose(np.array(strips[1]), segments[1], rtol=1e-6, atol=1e-9)


def test_the_part_is_coloured_by_the_depth_removed_growing_over_time(tmp_path):
    from cmffc.analysis.recording import depth_colours, record
    from cmffc.scenario import build
    from cmffc.scenario.cases import scenario
    from cmffc.scenario.removal import removal_of

    spec = scenario("polish-plane-ur5").replace(
        {"process": {"preston": 1e-12, "pad_radius": 0.01}, "simulation.duration": 4.0}
    )
    built = build(spec)
    result = built.run()
    removed = removal_of(spec, built.plane, result.columns(), snapshots=8)
    assert len(removed.history) == 8
    # the history grows to the final map
    np.testing.assert_array_equal(removed.history[-1][1], removed.depth)
    sums = [float(np.sum(d)) for _, d in removed.history]
    assert all(b >= a for a, b in itertools.pairwise(sums))
    rrd = record(result, built.robot, built.plane, tmp_path / "r.rrd", removal=removed)
    found = columns(rrd, "/world/removal")
    times = found["time"]
    assert len(times) == 8
    colours = found["Points3D:colors"]
    first, last = np.array(colours[0], dtype=np.uint32), np.array(colours[-1], dtype=np.uint32)
    top = float(np.percentile(removed.depth[removed.sites.region], 99.0))
    expected = depth_colours(removed.depth, top).astype(np.uint32)
    packed = (expected[:, 0] << 24) | (expected[:, 1] << 16) | (expected[:, 2] << 8) | 255
    np.testing.assert_array_equal(last, packed)  # the last snapshot: the map's colours
    assert np.count_nonzero(first != last) > 0  # and it changed as the tool went
