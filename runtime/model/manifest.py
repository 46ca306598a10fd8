"""The generated artefacts' file names and the manifest that describes them."""

from __future__ import annotations

import hashlib
import json
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from ..errors import ModelBuildError
from .params import PARAM_NAMES

#: The package's generated/ folder (beside runtime/ in the package root).
GENERATED_DIR = Path(__file__).resolve().parents[2] / "generated"

C_SOURCE = "maryland_model.c"
SERIALISED = "maryland_model.casadi"
RUN_SOURCE = "maryland_run.c"
MANIFEST = "MANIFEST.json"


@dataclass(frozen=True, eq=False)
class Manifest:
    """``generated/MANIFEST.json``, parsed and checked against this runtime.

    Attributes
    ----------
    directory : Path
        Folder holding the artefacts.
    data : dict
        The parsed JSON.
    digest : str
        SHA-256 of the manifest file itself: the cache key of compiled code.
    """

    directory: Path
    data: dict[str, Any]
    digest: str

    @property
    def batch_size(self) -> int:
        return int(self.data["batch_size"])

    @property
    def function_names(self) -> list[str]:
        return list(self.data["functions"])

    def artefact(self, name: str) -> Path:
        """Path of artefact ``name`` after checking its SHA-256 against the manifest."""
        path = self.directory / name
        try:
            actual = hashlib.sha256(path.read_bytes()).hexdigest()
        except OSError as exc:
            raise ModelBuildError(f"generated file {path} cannot be read: {exc.strerror}") from exc
        if actual != self.data["files"].get(name):
            raise ModelBuildError(
                f"generated file {path} does not match {MANIFEST} (edited or corrupt): "
                "run `maryland generate`"
            )
        return path


def load_manifest(directory: Path | None = None) -> Manifest:
    """Read the manifest of the generated code shipped with this package."""
    directory = Path(directory or GENERATED_DIR)
    path = directory / MANIFEST
    try:
        raw = path.read_bytes()
    except OSError as exc:
        raise ModelBuildError(
            f"no generated model at {path}: run `maryland generate` ({exc.strerror})"
        ) from exc
    data = json.loads(raw)
    if tuple(data.get("param_names", ())) != PARAM_NAMES:
        raise ModelBuildError(
            f"{path} was generated for parameters {data.get('param_names')}, this runtime "
            f"uses {list(PARAM_NAMES)}: run `maryland generate`"
        )
    return Manifest(directory, data, hashlib.sha256(raw).hexdigest())
