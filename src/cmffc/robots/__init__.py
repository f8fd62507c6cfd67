"""Robot models shipped with cmffc."""

from __future__ import annotations

from cmffc.robots.dh import DHLink, build_dh_model, dh_friction
from cmffc.robots.puma560 import puma560

__all__ = ["DHLink", "build_dh_model", "dh_friction", "puma560"]
