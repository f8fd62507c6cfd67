"""What a mesh part costs beside the analytic sphere: the ``polish-sphere-ur5`` job on both.

The part is an icosphere of 81,920 faces (edges of 4.7 mm) on the analytic sphere's place,
written as a binary STL in millimetres, as a CAD export would be. The script prints, for
each of ``--repeats`` alternating runs, the wall time of building the job (reading and
preparing the part) and of running it, then the medians, the ratio of the runs' medians
(the issue's target: at most 1.5), and the contact query's cost per call against the
sphere's, and how far the mesh job's trace lies from the sphere's.

    python benchmarks/mesh_part.py [--repeats 5] [--subdivisions 6] [--plant mujoco]
"""

from __future__ import annotations

import argparse
import statistics
import tempfile
import time
from pathlib import Path

import numpy as np
import trimesh

from cmffc.scenario import build, load

SHIPPED = Path(__file__).parents[1] / "src" / "cmffc" / "scenario" / "shipped"


def per_call_us(surface, points: np.ndarray) -> float:
    """Median over 5 passes of one depth query's cost [µs] along a stroke's points."""
    out = []
    for _ in range(5):
        start = time.perf_counter()
        for p in points:
            surface.normal_force(p, np.zeros(3))
        out.append((time.perf_counter() - start) / len(points) * 1e6)
    return statistics.median(out)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--subdivisions", type=int, default=6)
    parser.add_argument(
        "--plant",
        choices=("pinocchio", "mujoco"),
        default="pinocchio",
        help="the physics of both jobs (on MuJoCo the mesh is its tangent patch)",
    )
    args = parser.parse_args()
    spec, folder = load(SHIPPED / "polish-sphere-ur5.toml")
    spec = spec.replace({"simulation.plant": args.plant})
    sphere = build(spec, folder)
    with tempfile.TemporaryDirectory() as tmp:
        ico = trimesh.creation.icosphere(subdivisions=args.subdivisions, radius=250.0)
        stl = Path(tmp) / "ball.stl"
        ico.export(stl)
        mesh_spec = spec.replace(
            {
                "object.shape": "mesh",
                "object.file": str(stl),
                "object.units": "mm",
                "object.position": sphere.plane.center.tolist(),
            }
        )
        times: dict[str, list[float]] = {"sphere": [], "mesh": [], "mesh build": []}
        traces = {}
        for _ in range(args.repeats):
            for name, scenario in (("sphere", spec), ("mesh", mesh_spec)):
                start = time.perf_counter()
                built = build(scenario, folder)
                if name == "mesh":
                    times["mesh build"].append(time.perf_counter() - start)
                start = time.perf_counter()
                traces[name] = built.run()
                times[name].append(time.perf_counter() - start)
                if name == "mesh":
                    meshed = built
        print(
            f"part: {len(ico.faces)} faces; {args.repeats} alternating runs of each job "
            f"on the {args.plant} plant"
        )
        for name, values in times.items():
            runs = " ".join(f"{v:.3f}" for v in values)
            print(f"{name:11s} median {statistics.median(values):.3f} s   runs: {runs}")
        ratio = statistics.median(times["mesh"]) / statistics.median(times["sphere"])
        print(f"run time ratio mesh / sphere: {ratio:.2f} (target <= 1.5)")
        points = traces["mesh"].position[::2]
        mesh_us = per_call_us(meshed.plane, points)
        sphere_us = per_call_us(sphere.plane, points)
        print(f"contact query: mesh {mesh_us:.2f} us, sphere {sphere_us:.2f} us per call")
        a, m = traces["sphere"], traces["mesh"]
        rms = float(np.sqrt(np.mean((a.contact_force - m.contact_force) ** 2)))
        gap = float(np.max(np.linalg.norm(a.position - m.position, axis=1)))
        print(
            f"mesh vs sphere: force RMS difference {rms:.4f} N "
            f"({100 * rms / a.desired_force:.3f} % of Fd), tool point {gap * 1e6:.1f} um at most"
        )


if __name__ == "__main__":
    main()
