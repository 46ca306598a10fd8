"""Shared fixtures: a private model cache, robots for the presets, Hypothesis profiles.

Helpers that tests import (workspace box, random states, the command line)
are in ``helpers/``; this file is not imported by tests.
"""

from __future__ import annotations

import os
from pathlib import Path

import pytest
from hypothesis import settings

from maryland import Params, Robot

settings.register_profile("ci", max_examples=200, deadline=None, derandomize=True)
settings.register_profile("dev", max_examples=100, deadline=None)
settings.load_profile("ci")

#: The repository's root folder: the package ``maryland`` itself (its __init__.py).
REPOSITORY = Path(__file__).resolve().parents[1]


def pytest_collection_modifyitems(session, config, items):
    """Keep pytest from importing the repository's own ``__init__.py``.

    The root folder has an ``__init__.py`` (it is the package), so pytest sees
    it as a test package and, before the first test, imports that file to
    look for ``setup_module``: under the folder's name (a second copy of the
    package, e.g. ``main.runtime...``), or, where the clone's folder name is
    not an identifier (``ci-clone``), as a top-level ``__init__`` whose
    relative imports fail, and every test errors. It holds no tests or
    fixtures; the tests use the installed ``maryland``.
    """
    for item in items:
        for node in item.listchain():
            if isinstance(node, pytest.Package) and node.path == REPOSITORY:
                node.setup = lambda: None  # type: ignore[method-assign]
                return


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
