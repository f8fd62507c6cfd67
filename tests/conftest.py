"""Shared fixtures: models are built once per module, randomness is seeded."""

from __future__ import annotations

import os
import warnings

import numpy as np
import pytest

os.environ.setdefault("MPLBACKEND", "Agg")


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
