"""Choosing the plant: works without cmffc[mujoco], refuses what it cannot do."""

from __future__ import annotations

import subprocess
import sys

import pytest

from cmffc.exceptions import ConfigError
from cmffc.sim.loop import Settings


def test_the_core_and_the_pinocchio_plant_never_load_mujoco():
    code = (
        "import sys, cmffc, cmffc.sim.loop, cmffc.scenario\n"
        "from cmffc.scenario import build, cases\n"
        "b = build(cases.scenario('cmffc-critical'))\n"
        "from cmffc.sim.loop import make_arm\n"
        "make_arm(b.robot, b.plane, b.q0, b.settings, b.servo)\n"
        "assert 'mujoco' not in sys.modules, 'mujoco was imported'\n"
    )
    subprocess.run([sys.executable, "-c", code], check=True, timeout=300)


def test_an_unknown_plant_is_refused_with_the_choices():
    with pytest.raises(ConfigError, match=r"plant = 'bullet'.*pinocchio, mujoco"):
        Settings(plant="bullet")


def test_a_scenario_key_names_the_plants_it_takes():
    from cmffc.scenario import cases

    with pytest.raises(ConfigError, match=r"simulation\.plant"):
        cases.scenario("cmffc-critical").replace({"simulation.plant": "bullet"})


def test_without_mujoco_the_mujoco_plant_says_how_to_install_it(monkeypatch):
    from cmffc.scenario import build, cases

    monkeypatch.setitem(sys.modules, "mujoco", None)  # import mujoco raises ImportError
    built = build(cases.scenario("cmffc-critical").replace({"simulation.plant": "mujoco"}))
    with pytest.raises(ConfigError, match=r"pip install 'cmffc\[mujoco\]'"):
        built.run()
