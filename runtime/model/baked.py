"""Constant-folded ("baked") variants of the model for one parameter set.

``maryland generate --bake FILE`` takes the serialised functions of
``generated/``, substitutes the parameter vector of FILE as constants (CasADi
folds every operation on constants while building the graph), generates C and
compiles it into the per-user cache under a key of the manifest hash and the
exact parameter values. The functions keep their ``params`` input, unused, so
callers need not know which variant they got; `Robot` picks the baked one
whenever its parameters match exactly. scripts/benchmark.py reports whether
baking is faster.
"""

from __future__ import annotations

import hashlib
import json
import tempfile
from functools import cache
from pathlib import Path

import casadi as ca
import numpy as np

from ..choices import Backend
from ..fileio import json_bytes
from . import compiled
from .manifest import Manifest, load_manifest
from .params import Params
from .point_maps import batched

BAKED_SOURCE = "maryland_model_baked.c"
PARAMS_RECORD = "params.json"


def baked_dir(manifest: Manifest, params: Params) -> Path:
    """Cache folder of the variant of ``manifest``'s model baked for ``params``."""
    key = hashlib.sha256(manifest.digest.encode() + params.vector().tobytes()).hexdigest()[:20]
    return compiled.cache_root() / "baked" / key


def _bake(function: ca.Function, params_vector: np.ndarray) -> ca.Function:
    inputs = function.sx_in()
    index = function.index_in("params")
    values = [ca.DM(params_vector) if i == index else x for i, x in enumerate(inputs)]
    outputs = ca.cse(function.call(values))
    return ca.Function(function.name(), inputs, outputs, function.name_in(), function.name_out())


def build(params: Params, manifest: Manifest | None = None) -> Path:
    """Generate and compile the baked variant for ``params``; returns the library path.

    Raises
    ------
    CompilerUnavailableError
        Baking needs a working C compiler.
    """
    manifest = manifest or load_manifest()
    vm = compiled.load_vm_functions(manifest)
    vector = params.vector()
    singles = [_bake(f, vector) for f in vm.values() if f.is_a("SXFunction")]
    functions = [*singles, *(batched(f, manifest.batch_size) for f in singles)]
    folder = baked_dir(manifest, params)
    with tempfile.TemporaryDirectory(prefix="maryland-bake-") as scratch:
        generator = ca.CodeGenerator(BAKED_SOURCE, {"with_header": False})
        for function in functions:
            generator.add(function)
        generator.generate(scratch + "/")
        source = (Path(scratch) / BAKED_SOURCE).read_bytes()
    compiled.write_cache_file(folder / BAKED_SOURCE, source)
    library = compiled.compile_source(folder / BAKED_SOURCE, folder / compiled.LIBRARY_NAME)
    record = {"name": params.name, "params": vector.tolist(), "manifest": manifest.digest}
    compiled.write_cache_file(folder / PARAMS_RECORD, json_bytes(record))
    return library


def find(params: Params, manifest: Manifest) -> Path | None:
    """The compiled baked library for exactly these parameters, if one was built."""
    folder = baked_dir(manifest, params)
    library = folder / compiled.LIBRARY_NAME
    try:
        record = json.loads((folder / PARAMS_RECORD).read_text())
    except (OSError, ValueError):
        return None
    same = (
        record.get("manifest") == manifest.digest
        and record.get("params") == params.vector().tolist()
    )
    return library if same and compiled.is_intact(library) else None


@cache
def _load_library(library: Path, manifest: Manifest) -> compiled.LoadedModel:
    functions = compiled.load_external_functions(manifest, library)
    return compiled.LoadedModel(functions, Backend.BAKED, library, manifest)


def load(params: Params, manifest: Manifest) -> compiled.LoadedModel | None:
    """The baked model for exactly ``params``, or None when none was built."""
    library = find(params, manifest)
    return None if library is None else _load_library(library, manifest)
