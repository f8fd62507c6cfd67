"""The world the tool touches: workpiece surfaces with their contact laws, the F/T sensor."""

from __future__ import annotations

from cmffc.world.heightfield import HeightField, load_heightfield
from cmffc.world.mesh import MeshSurface, load_mesh
from cmffc.world.sensor import GRAVITY, Mount, SimulatedSensor, ToolLoad
from cmffc.world.surfaces import Cylinder, Plane, Sphere, Surface

__all__ = [
    "GRAVITY",
    "Cylinder",
    "HeightField",
    "MeshSurface",
    "Mount",
    "Plane",
    "SimulatedSensor",
    "Sphere",
    "Surface",
    "ToolLoad",
    "load_heightfield",
    "load_mesh",
]
