"""Shared fixtures: a private model cache, robots for the presets, Hypothesis profiles.

Helpers that tests import (workspace box, random states, the command line)
are in ``helpers/``; this file is not imported by tests.
"""

from __future__ import annotations

import os

import pytest
from hypothesis import settings

from maryland import Params, Robot

settings.register_profile("ci", max_examples=200, deadline=None, derandomize=True)
settings.register_profile("dev", max_examples=100, deadline=None)
settings.load_profile("ci")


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
