"""Force controllers: CMFFC (Eqs. 6, 7, 19), HCC (Eqs. 11, 16), damping and supervisor."""

from __future__ import annotations

from cmffc.control.cmffc import CartesianCmffc, JointCmffc, compliance_step, discretise
from cmffc.control.damping import CriticalDamping, critical_damping
from cmffc.control.hcc import Hcc
from cmffc.control.supervisor import Phase, Supervisor
from cmffc.control.types import Command, JointReference, Sample

__all__ = [
    "CartesianCmffc",
    "Command",
    "CriticalDamping",
    "Hcc",
    "JointCmffc",
    "JointReference",
    "Phase",
    "Sample",
    "Supervisor",
    "compliance_step",
    "critical_damping",
    "discretise",
]
