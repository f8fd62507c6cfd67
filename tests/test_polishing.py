"""Motion along a surface under force: friction, the task frame, the stroke and its metrics."""

from __future__ import annotations

import numpy as np
import pytest

from cmffc import ConfigError
from cmffc.control.paths import LinePath
from cmffc.scenario import build
from cmffc.scenario import cases as paper
from cmffc.world.surfaces import Plane


def test_friction_opposes_the_slip_with_mu_times_the_normal_force():
    plane = Plane([0.0, 0, 0], [0.0, 0, 1.0], 1e4, 0.0, friction=0.3, slip_speed=1e-4)
    inside = np.array([0.0, 0.0, -1e-3])  # 10 N of spring
    force = plane.force(inside, np.array([0.05, 0.0, 0.0]))
    assert force[2] == pytest.approx(10.0)
    assert force[0] == pytest.approx(-3.0, rel=1e-5)  # sliding: Coulomb's mu f_n
    slow = plane.force(inside, np.array([1e-6, 0.0, 0.0]))
    assert abs(slow[0]) < 0.1  # regularised near zero slip: smooth, no jump
    assert plane.force(np.array([0.0, 0, 1e-3]), np.zeros(3)) is None  # no contact


def test_a_stroke_starts_and_stops_smoothly_and_covers_its_length():
    path = LinePath(np.array([1.0, 1.0, 0.0]), 0.2, 0.05, 0.5)
    ts = np.linspace(-0.1, path.duration + 0.1, 20001)
    s = np.array([np.linalg.norm(path(t)[0]) for t in ts])
    v = np.array([path(t)[1] @ path.direction for t in ts])
    a = np.array([path(t)[2] @ path.direction for t in ts])
    assert s[-1] == pytest.approx(0.2, rel=1e-12)
    assert v.max() == pytest.approx(0.05, rel=1e-12)
    dt = ts[1] - ts[0]
    # velocity and acceleration are continuous, and each is the derivative of the last
    assert np.max(np.abs(np.diff(v))) < 1e-3 * 0.05
    assert np.max(np.abs(np.diff(a))) < 1e-2 * np.max(np.abs(a))
    np.testing.assert_allclose(np.gradient(s, dt)[1:-1], v[1:-1], atol=1e-6)
    np.testing.assert_allclose(np.gradient(v, dt)[1:-1], a[1:-1], atol=1e-4)
    with pytest.raises(ConfigError, match="exceeds the length"):
        LinePath(np.array([1.0, 0, 0]), 0.01, 0.05, 0.5)
    with pytest.raises(ConfigError, match="along the object's normal"):
        path.on_plane([1.0, 1.0, 0.0])


def test_the_shipped_polishing_job_meets_its_targets():
    spec = paper.scenario("polish-plane-ur5")
    built = build(spec)
    r = built.run()
    p = built.path_summary(r)
    fd = spec.controller.desired_force
    assert p.samples > 1000  # the whole 4.5-s stroke
    assert p.force_rms_error <= 0.03 * fd
    assert p.contact_losses == 0
    assert p.tool_angle_error_max_deg <= 2.0
    assert p.path_error_rms <= 1e-3
    # the stroke really went 0.2 m along the surface, at the plane's height
    start = np.searchsorted(r.t, built.supervisor.path_start)
    moved = r.position[-1] - r.position[start]
    assert np.linalg.norm(moved) == pytest.approx(0.2, rel=0.01)
    assert abs(moved @ built.plane.normal) < 1e-3


def test_without_the_tare_and_gravity_compensation_the_tool_weight_spoils_the_force():
    spec = paper.scenario("polish-plane-ur5").replace(
        {"sensor.gravity_compensation": False, "sensor.tare_samples": 0}
    )
    built = build(spec)
    p = built.path_summary(built.run())
    # the 1.5-kg tool's weight along the normal of a plane tilted 30 deg: 12.7 N
    assert p.force_rms_error == pytest.approx(1.5 * 9.80665 * np.cos(np.radians(30)), rel=0.05)


def test_the_object_task_frame_needs_the_normal_among_its_force_axes():
    spec = paper.scenario("polish-plane-ur5").replace({"controller.force_axes": [0]})
    with pytest.raises(ConfigError, match="normal is task axis 2"):
        build(spec)


def test_a_scenario_without_a_path_has_no_stroke_metrics():
    built = build(paper.scenario("cmffc-critical"))
    with pytest.raises(ConfigError, match="no \\[path\\]"):
        built.path_summary(built.run())


def test_a_sphere_pushes_along_its_local_normal_and_carries_a_frame_along_a_great_circle():
    from cmffc.world.surfaces import Sphere

    sphere = Sphere([0.0, 0.0, 0.0], 0.25, [0.0, 0.0, 1.0], 1e4, 0.0)
    p = np.array([0.0, 0.24, 0.0])  # 10 mm deep on the side
    force = sphere.force(p, np.zeros(3))
    np.testing.assert_allclose(force, [0.0, 100.0, 0.0], rtol=1e-12)
    assert sphere.force(np.array([0.0, 0.0, 0.26]), np.zeros(3)) is None
    start = np.array([0.0, 0.0, 0.249])
    end, turn = sphere.along(start, np.array([1.0, 0.0, 0.0]), 0.249 * np.pi / 2)
    np.testing.assert_allclose(end, [0.249, 0.0, 0.0], atol=1e-12)  # a quarter circle
    np.testing.assert_allclose(turn @ [0.0, 0.0, 1.0], [1.0, 0.0, 0.0], atol=1e-12)
    assert sphere.balanced_position(np.array([0.0, 0.3, 0.0]), 5.0) == pytest.approx(
        [0.0, 0.25 - 5e-4, 0.0]
    )


@pytest.mark.parametrize("case", ["polish-sphere-ur5", "polish-sphere-panda"])
def test_the_shipped_sphere_jobs_meet_their_targets_and_need_gravity_compensation(case):
    spec = paper.scenario(case)
    built = build(spec)
    p = built.path_summary(built.run())
    fd = spec.controller.desired_force
    assert p.force_rms_error <= 0.03 * fd
    assert p.contact_losses == 0
    assert p.tool_angle_error_max_deg <= 2.0  # the tool turns 46 deg along the stroke
    assert p.path_error_rms <= 1e-3
    # the tool turns, so a tare at the start pose no longer removes its weight
    off = build(spec.replace({"sensor.gravity_compensation": False}))
    worse = off.path_summary(off.run())
    assert worse.force_rms_error > 10.0 * p.force_rms_error


def test_a_cylinder_pushes_from_its_axis_and_a_stroke_follows_a_helix():
    from cmffc.world.surfaces import Cylinder

    cyl = Cylinder([0.0, 0.0, 0.0], [0.0, 1.0, 0.0], 0.2, [0.0, 0.0, 1.0], 1e4, 0.0)
    force = cyl.force(np.array([0.0, 5.0, 0.19]), np.zeros(3))  # anywhere along the axis
    np.testing.assert_allclose(force, [0.0, 0.0, 100.0], rtol=1e-12)
    start = np.array([0.0, 0.0, 0.19])
    # along the axis: straight, no turn; around it: a circle of the start's radius
    end, turn = cyl.along(start, np.array([0.0, 1.0, 0.0]), 0.3)
    np.testing.assert_allclose(end, [0.0, 0.3, 0.19], atol=1e-12)
    np.testing.assert_allclose(turn, np.eye(3), atol=1e-12)
    end, turn = cyl.along(start, np.array([1.0, 0.0, 0.0]), 0.19 * np.pi / 2)
    np.testing.assert_allclose(end, [0.19, 0.0, 0.0], atol=1e-12)
    # at 45 deg: half of the length along the axis, the rest around it
    end, _ = cyl.along(start, np.array([1.0, 1.0, 0.0]), 0.1)
    assert end[1] == pytest.approx(0.1 / np.sqrt(2))
    assert np.hypot(end[0], end[2]) == pytest.approx(0.19)
    with pytest.raises(ConfigError, match="perpendicular"):
        Cylinder([0.0, 0, 0], [0.0, 0.0, 1.0], 0.2, [0.0, 0.0, 1.0], 1e4, 0.0)


def test_polishing_a_cylinder_along_a_helix_keeps_the_force_and_the_tool_normal():
    spec = paper.scenario("polish-sphere-ur5").replace(
        {"object.shape": "cylinder", "object.axis": [1.0, 1.0, 0.0]}
    )
    built = build(spec)
    p = built.path_summary(built.run())
    assert p.force_rms_error <= 0.03 * 10.0
    assert p.contact_losses == 0
    assert p.tool_angle_error_max_deg <= 2.0
    assert p.path_error_rms <= 1e-3
    with pytest.raises(ConfigError, match=r"object\.axis: required of object\.shape = .cylinder."):
        build(spec.replace({"object.axis": None}))


def test_cmffc_simulate_draws_the_stroke_of_a_polishing_job(tmp_path, capsys):
    from cmffc.cli import main

    assert main(["simulate", "polish-plane-ur5", "--out", str(tmp_path)]) == 0
    out = capsys.readouterr().out
    assert "force_rms_error" in out
    assert "tool_angle_error_max_deg" in out
    assert (tmp_path / "polish-plane-ur5-path.png").stat().st_size > 10_000


def test_a_runtime_target_drives_the_tool_along_the_surface_and_changes_the_force():
    from cmffc.sim.loop import simulate

    spec = paper.scenario("polish-plane-ur5").replace({"path": None, "simulation.duration": 5.0})
    built = build(spec)
    start = built.robot.pose(built.q0)
    tangent = np.array([1.0, 0.0, 0.0])  # in the tilted plane (its normal has no x)

    def targets(t):  # an external planner: after 2 s, 30 mm along x and 15 N
        if t < 2.0:
            return None, None
        pose = start.copy()
        pose[:3, 3] = start[:3, 3] + 0.03 * min(1.0, (t - 2.0) / 1.0) * tangent
        return pose, np.concatenate((15.0 * built.plane.normal, np.zeros(3)))

    r = simulate(
        built.robot,
        built.plane,
        built.controller,
        built.q0,
        servo=built.servo,
        settings=built.settings,
        sensor=built.sensor,
        targets=targets,
        target_sink=built.target_sink,
    )
    late = r.t >= 4.0
    assert np.mean(r.contact_force[late]) == pytest.approx(15.0, rel=0.01)
    moved = (r.position[-1] - r.position[np.searchsorted(r.t, 2.0)]) @ tangent
    assert moved == pytest.approx(0.03, abs=0.001)
    with pytest.raises(ConfigError, match="only a force along the normal"):
        built.controller.set_target(wrench=[1.0, 0, 0, 0, 0, 0])


def test_a_raster_is_strokes_from_rest_to_rest_and_a_waypoint_file_is_read(tmp_path):
    from cmffc.control.paths import raster

    path = raster([1.0, 0, 0], [0, 1.0, 0], 0.1, 3, 0.02, 0.05, 0.5, dwell=0.0)
    np.testing.assert_allclose(path.points[-1], [0.1, 0.04, 0.0])
    assert len(path.points) == 6  # 3 strokes and 2 steps across, from the origin
    # every waypoint is reached at rest, and the speed never exceeds the cruising one
    for start in path._starts[1:]:
        _, velocity, _ = path(float(start))
        assert np.linalg.norm(velocity) < 1e-9
    ts = np.linspace(0.0, path.duration, 5001)
    assert max(np.linalg.norm(path(t)[1]) for t in ts) <= 0.05 + 1e-12
    # the short steps across (20 mm < 0.05 m/s x 0.5 s) are slowed so that they can stop
    assert path._speeds[1] == pytest.approx(0.02 / 0.5)
    csv = tmp_path / "points.csv"
    csv.write_text("u,v\n0.05,0.0\n0.05,0.02\n0.0,0.02\n")
    job = tmp_path / "job.toml"
    text = paper.scenario_text("polish-plane-ur5").replace(
        "direction = [1.0, 0.0, 0.0]\nlength = 0.2",
        'shape = "waypoints"\nfile = "points.csv"\ndirection = [1.0, 0.0, 0.0]',
    )
    job.write_text(text.replace("duration = 7.5", "duration = 6.0"))
    from cmffc.scenario import load

    spec, folder = load(job)
    built = build(spec, folder)
    r = built.run()
    p = built.path_summary(r)
    assert p.contact_losses == 0
    assert p.force_rms_error <= 0.03 * 10.0
    assert p.path_error_rms <= 1e-3
    # the tool came back to 20 mm across the first stroke's start
    start = np.searchsorted(r.t, built.supervisor.path_start)
    u = built.supervisor.path.direction
    v = np.cross(-built.plane.normal, u)
    moved = r.position[-1] - r.position[start]
    assert moved @ u == pytest.approx(0.0, abs=1e-3)
    assert moved @ v == pytest.approx(0.02, abs=1e-3)


def test_a_raster_on_the_sphere_keeps_the_force():
    spec = paper.scenario("polish-sphere-ur5").replace(
        {
            "path.shape": "raster",
            "path.length": 0.1,
            "path.rows": 3,
            "path.spacing": 0.02,
            "simulation.duration": 12.0,
        }
    )
    built = build(spec)
    p = built.path_summary(built.run())
    assert p.contact_losses == 0
    assert p.force_rms_error <= 0.03 * 10.0
    assert p.tool_angle_error_max_deg <= 2.0
    assert p.path_error_rms <= 1e-3


def test_a_circle_leaves_along_its_direction_closes_and_is_polished_on_the_plane():
    from cmffc.control.paths import CirclePath

    u, v = np.array([1.0, 0, 0]), np.array([0, 1.0, 0])
    circle = CirclePath(u, v, 0.04, 0.05, 0.5, dwell=0.0)
    end = circle(circle.duration)[0]
    assert np.linalg.norm(end) < 1e-12  # back at the start
    half = circle(0.5 * circle.duration)[0]
    assert half == pytest.approx([0.0, 0.08, 0.0], abs=1e-9)  # the far side: 2 r across
    _, velocity, _ = circle(0.25)
    assert velocity[1] >= 0.0  # it turns towards v
    with pytest.raises(ConfigError, match="circle's length"):
        CirclePath(u, v, 0.001, 0.05, 0.5)
    spec = paper.scenario("polish-plane-ur5").replace(
        {"path.shape": "circle", "path.radius": 0.04, "simulation.duration": 8.5}
    )
    built = build(spec)
    p = built.path_summary(built.run())
    assert p.contact_losses == 0
    assert p.force_rms_error <= 0.03 * 10.0
    assert p.path_error_rms <= 1e-3


def test_a_set_tilt_leans_the_tool_forward_along_the_stroke_and_keeps_the_force():
    spec = paper.scenario("polish-plane-ur5").replace({"path.tilt": 10.0})
    built = build(spec)
    r = built.run()
    p = built.path_summary(r)  # the tool angle error is taken from the tilt
    assert p.force_rms_error <= 0.03 * 10.0
    assert p.contact_losses == 0
    assert p.tool_angle_error_max_deg <= 2.0
    axis = built.robot.pose(r.q[-1])[:3, 2]  # from the flange to the tool tip
    normal = built.plane.surface_normal(r.position[-1])
    assert np.degrees(np.arccos(-axis @ normal)) == pytest.approx(10.0, abs=0.5)
    direction = built.supervisor.path.direction
    assert axis @ direction < 0.0  # the tip trails: the flange leads along the stroke
    with pytest.raises(ConfigError, match="tilt needs a path with a dwell > 0"):
        build(spec.replace({"path.dwell": 0.0}))


def test_a_sensor_mounted_above_the_tool_and_turned_keeps_the_polishing_targets():
    spec = paper.scenario("polish-sphere-ur5").replace(
        {"sensor.mount_offset": [0.0, 0.0, -0.12], "sensor.mount_abc_deg": [30.0, 0.0, 0.0]}
    )
    built = build(spec)
    p = built.path_summary(built.run())
    assert p.force_rms_error <= 0.03 * 10.0
    assert p.contact_losses == 0
    assert p.tool_angle_error_max_deg <= 2.0


def _simulate_for(case: str, duration: float, tmp_path, capsys) -> tuple[str, list[str]]:
    from cmffc.cli.main import main

    text = paper.scenario_text(case).replace("duration = 7.5", f"duration = {duration!r}")
    file = tmp_path / f"{case}.toml"
    file.write_text(text)
    out = tmp_path / "out"
    assert main(["simulate", str(file), "--out", str(out), "--force"]) == 0
    printed = capsys.readouterr().out
    return printed, sorted(p.name for p in out.iterdir() if not p.name.startswith("."))


def test_a_run_that_ends_before_its_stroke_writes_its_outputs_and_says_so(tmp_path, capsys):
    # the sphere job ends at 1.3 s, before the stroke starts (it used to end in a
    # matplotlib traceback from the path figure, writing nothing)
    printed, files = _simulate_for("polish-sphere-ur5", 1.3, tmp_path, capsys)
    case = "polish-sphere-ur5"
    assert files == [f"{case}-path.png", f"{case}.csv", f"{case}.png"]
    assert "warning: the path was not reached: the run ended at t = 1.296 s" in printed
    assert "peak_force" in printed  # the summary is printed too


def _phases(case: str) -> dict[str, tuple[float, float]]:
    """The times [s] a full run of ``case`` spends in each phase (approach … after)."""
    built = build(paper.scenario(case))
    result = built.run()
    sup = built.supervisor
    contact = float(result.t[np.argmax(result.contact_force > 0.0)])
    start = sup.path_start
    end = start + sup.path.duration
    return {
        "approach": (0.0, contact),
        "dwell": (contact, start),  # the switch to force control, then the dwell
        "stroke": (start, end),
        "after": (end, float(result.t[-1])),  # at rest at the stroke's end
    }


_PHASES: dict[str, dict[str, tuple[float, float]]] = {}


@pytest.mark.slow
@pytest.mark.parametrize("case", ["polish-plane-ur5", "polish-sphere-ur5", "polish-sphere-panda"])
@pytest.mark.parametrize("phase", ["approach", "dwell", "stroke", "after"])
def test_a_run_ending_in_any_phase_of_a_shipped_job_writes_its_outputs(
    tmp_path, capsys, case, phase
):
    from hypothesis import given, settings
    from hypothesis import strategies as st

    from cmffc.cli.main import main

    phases = _PHASES.setdefault(case, _phases(case))
    low, high = phases[phase]
    assert high > low + 0.02, phases  # every phase lasts (the job is what it says)

    @settings(max_examples=2, deadline=None, database=None)
    @given(st.floats(0.05, 0.95))
    def ends_there(fraction: float) -> None:
        duration = round(low + fraction * (high - low), 3)
        if phase == "approach":
            # a run that cannot reach the part is refused before it runs, naming the keys
            # (scenario.checks.check_reachable): a clear error, no traceback, no output
            file = tmp_path / "approach.toml"
            file.write_text(
                paper.scenario_text(case).replace("duration = 7.5", f"duration = {duration!r}")
            )
            out = tmp_path / "refused"
            assert main(["simulate", str(file), "--out", str(out)]) == 2
            err = capsys.readouterr().err
            assert "after the end of the run (simulation.duration = " in err, err
            assert not any(p.suffix in (".csv", ".png") for p in out.iterdir())
            return
        printed, files = _simulate_for(case, duration, tmp_path, capsys)
        assert files == [f"{case}-path.png", f"{case}.csv", f"{case}.png"], printed
        assert "peak_force" in printed
        reached = phase in ("stroke", "after")
        assert ("the path was not reached" in printed) == (not reached), printed
        assert ("the path was cut short" in printed) == (phase == "stroke"), printed
        assert ("force_rms_error" in printed) == reached, printed

    ends_there()
