"""Shared fixtures: robots for the presets and a seeded random workspace sampler."""

from __future__ import annotations

import os
import subprocess
import sys

import numpy as np
import pytest
from hypothesis import settings

from maryland import Params, Robot

settings.register_profile("ci", max_examples=200, deadline=None, derandomize=True)
settings.register_profile("dev", max_examples=100, deadline=None)
settings.load_profile("ci")

#: A box inside the Maryland (with offsets) workspace, away from its boundary.
WORKSPACE_LOW = np.array([-0.08, -0.08, 0.18])
WORKSPACE_HIGH = np.array([0.08, 0.08, 0.42])


@pytest.fixture(scope="session", autouse=True)
def _private_model_cache(tmp_path_factory):
    """Every test session compiles into its own cache: the build path is tested
    from scratch, and nothing baked in the user's cache changes the backend."""
    os.environ["MARYLAND_CACHE_DIR"] = str(tmp_path_factory.mktemp("model-cache"))


@pytest.fixture(scope="session")
def maryland() -> Robot:
    return Robot.preset("maryland")


@pytest.fixture(scope="session")
def zero_offset() -> Robot:
    return Robot.preset("maryland-zero-offset")


@pytest.fixture(scope="session")
def falcon() -> Robot:
    return Robot.preset("falcon")


@pytest.fixture(scope="session")
def maryland_params() -> Params:
    return Params.preset("maryland")


def random_states(seed: int, count: int) -> dict[str, np.ndarray]:
    """Seeded platform states inside `WORKSPACE_LOW`..`WORKSPACE_HIGH` (SI)."""
    rng = np.random.default_rng(seed)
    return {
        "p": rng.uniform(WORKSPACE_LOW, WORKSPACE_HIGH, size=(count, 3)),
        "p_dot": rng.normal(0.0, 0.3, size=(count, 3)),
        "p_ddot": rng.normal(0.0, 2.0, size=(count, 3)),
        "tau": rng.normal(0.0, 1.0, size=(count, 3)),
        "f_ext": rng.normal(0.0, 2.0, size=(count, 3)),
    }


def run_cli(*args: str) -> subprocess.CompletedProcess:
    """``maryland ARGS`` in a fresh interpreter, output captured (5 min limit)."""
    return subprocess.run(
        [sys.executable, "-m", "maryland.cli", *args], capture_output=True, text=True, timeout=300
    )
