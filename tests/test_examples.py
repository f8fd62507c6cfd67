"""Every example runs as a script and says what it should."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

EXAMPLES = Path(__file__).resolve().parent.parent / "examples"


def run(name: str, *args: str, cwd: Path) -> str:
    out = subprocess.run(
        [sys.executable, str(EXAMPLES / name), *args],
        capture_output=True,
        text=True,
        timeout=600,
        cwd=cwd,
    )
    assert out.returncode == 0, out.stdout + out.stderr
    return out.stdout


def test_every_example_is_tested():
    tested = {
        "press_puma560.py",
        "stiffness_study_puma560.py",
        "custom_controller_puma560.py",
        "rsi_pair_puma560.py",
    }
    assert {p.name for p in EXAMPLES.glob("*.py")} == tested


def test_press_example_prints_metrics_and_writes_a_figure(tmp_path):
    out = run("press_puma560.py", "--out", str(tmp_path / "p"), cwd=tmp_path)
    assert "peak_force" in out
    assert (tmp_path / "p" / "cmffc-critical.png").stat().st_size > 10_000


def test_stiffness_study_prints_a_row_per_stiffness(tmp_path):
    out = run(
        "stiffness_study_puma560.py", "--duration", "2.5", "--stiffness", "1e2", "1e3", cwd=tmp_path
    )
    rows = [line for line in out.splitlines()[1:] if line.strip()]
    assert len(rows) == 2
    assert "error" not in out


def test_custom_controller_presses_without_losing_contact(tmp_path):
    out = run("custom_controller_puma560.py", cwd=tmp_path)
    assert "contact losses 0" in out
    final = float(out.split("final ")[1].split(" N")[0])
    assert final == pytest.approx(1.0, abs=0.05)


def test_rsi_pair_example_runs_in_lockstep(tmp_path):
    out = run("rsi_pair_puma560.py", "--duration", "2", cwd=tmp_path)
    assert "listening on" in out
    assert "late 0," in out


def test_the_scanned_part_of_the_height_field_example_is_what_its_script_writes(tmp_path):
    run("heightfield/make_part.py", cwd=tmp_path)
    written = (tmp_path / "wavy-part.csv").read_text()
    assert written == (EXAMPLES / "heightfield" / "wavy-part.csv").read_text()


def test_the_cad_part_of_the_mesh_example_is_what_its_script_writes(tmp_path):
    pytest.importorskip("trimesh")
    run("mesh/make_part.py", cwd=tmp_path)

    def triangles(path):  # a binary STL's facets: normal, three corners (float32)
        record = np.dtype([("normal", "<f4", 3), ("corners", "<f4", (3, 3)), ("attr", "<u2")])
        data = path.read_bytes()
        count = int(np.frombuffer(data, "<u4", 1, 80)[0])
        return np.frombuffer(data, record, count, 84)

    written = triangles(tmp_path / "freeform-part.stl")
    shipped = triangles(EXAMPLES / "mesh" / "freeform-part.stl")
    assert written.size == shipped.size
    # the corners exactly; the facet normals to float32's last bits (numpy's builds may
    # differ in them: one facet's normal had y = -0.0 in one build and +0.0 in another)
    assert np.array_equal(written["corners"], shipped["corners"])
    np.testing.assert_allclose(written["normal"], shipped["normal"], rtol=0, atol=1e-6)


def test_the_examples_import_from_cmffc_and_at_most_one_subpackage():
    import ast

    for path in EXAMPLES.glob("*.py"):
        modules = set()
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, ast.ImportFrom) and (node.module or "").startswith("cmffc"):
                modules.add(node.module)
            elif isinstance(node, ast.Import):
                modules |= {a.name for a in node.names if a.name.startswith("cmffc")}
        subpackages = {m.split(".")[1] for m in modules if "." in m}
        assert len(subpackages) <= 1, f"{path.name} imports from {sorted(modules)}"


def test_the_public_namespace_holds_what_a_user_scripts_with():
    import cmffc

    for name in cmffc.__all__:
        assert getattr(cmffc, name) is not None
    result = cmffc.build(cmffc.case("cmffc-critical")).run()
    assert isinstance(result, cmffc.SimulationResult)
    assert cmffc.summarise(result).contact_losses == 0
