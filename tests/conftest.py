"""Shared fixtures: models are built once per module, randomness is seeded."""

from __future__ import annotations

import os
import warnings

import numpy as np
import pytest
from threadpoolctl import threadpool_limits

os.environ.setdefault("MPLBACKEND", "Agg")
# The suite runs on two xdist workers, and many tests start a client and an emulator of
# their own: one BLAS thread per process (children inherit it) keeps them from
# oversubscribing the cores. Only speed depends on it.
for _threads in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_threads, "1")
threadpool_limits(limits=1)  # numpy may have been imported before the variables were set


@pytest.fixture(scope="module")
def rng() -> np.random.Generator:
    return np.random.default_rng(20100101)


@pytest.fixture(scope="module")
def rtb_puma():
    """roboticstoolbox-python's PUMA560 with its friction (the toolbox default)."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        import roboticstoolbox as rtb

        return rtb.models.DH.Puma560()


def random_poses(robot, rng: np.random.Generator, count: int, margin: float = 0.05) -> np.ndarray:
    """Joint angles drawn uniformly inside the joint limits, `margin` rad from each end."""
    lo, hi = robot.lower_limits + margin, robot.upper_limits - margin
    return lo + (hi - lo) * rng.random((count, robot.n))


def assert_close(actual, expected, rel: float = 1e-12, what: str = "") -> None:
    """``max|actual - expected| <= rel * max|expected|``: a tolerance scaled to the quantity.

    For two code paths that compute the same number (Pinocchio's fused and single passes,
    expm and exp, ...): they round differently on different CPUs, so a comparison is only
    meaningful relative to the size of the quantity, never element by element or exact.
    """
    actual, expected = np.asarray(actual, dtype=float), np.asarray(expected, dtype=float)
    scale = float(np.max(np.abs(expected))) if expected.size else 0.0
    error = float(np.max(np.abs(actual - expected))) if expected.size else 0.0
    assert actual.shape == expected.shape, f"{what}: shapes {actual.shape} != {expected.shape}"
    assert error <= rel * max(scale, np.finfo(float).tiny), (
        f"{what}: largest difference {error:.3g} > {rel:g} x {scale:.3g}"
    )
