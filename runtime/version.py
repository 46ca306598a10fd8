"""The installed package's version (``maryland --version``, reports, run manifests)."""

from __future__ import annotations

from importlib.metadata import PackageNotFoundError, version

try:
    PACKAGE_VERSION = version("maryland")
except PackageNotFoundError:  # run from a source tree that was never installed
    PACKAGE_VERSION = "unknown (not installed)"
