"""Compile the generated C once per user and load it as CasADi functions.

The shared library lives in a per-user cache (``$MARYLAND_CACHE_DIR``, else
``$XDG_CACHE_HOME/maryland``, else ``~/.cache/maryland``) under a key made of
the manifest hash, the compiler and its flags. Building is safe when several
processes do it at once: each compiles to a private temporary file and renames
it into place (atomic), under a lock so that usually only one compiles. A
cache entry whose SHA-256 does not match its stamp, or that does not load, is
rebuilt.

Without a working C compiler the same functions are evaluated by CasADi's
virtual machine from ``maryland_model.casadi``, with one warning naming the
cost. `compile_cached` puts any other CasADi function (the simulation's
closed-loop chunks) through the same cache, addressed by its C source.
"""

from __future__ import annotations

import fcntl
import hashlib
import logging
import os
import shutil
import subprocess
import tempfile
import warnings
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from functools import cache
from pathlib import Path

import casadi as ca

from ..choices import Backend
from ..errors import ModelBuildError, OutputError
from ..fileio import atomic_write_bytes
from .manifest import C_SOURCE, SERIALISED, Manifest, load_manifest
from .point_maps import batched

CFLAGS = ("-O3", "-fPIC", "-shared")
_log = logging.getLogger(__name__)
LIBRARY_NAME = "libmaryland_model.so"

#: What the fallback costs (scripts/benchmark.py, section 4, measures it: the VM's
#: forward_dynamics map was 7x to 16x slower per point on the machines it ran on; a
#: single call from Python less, as Python's overhead dominates there).
VM_SLOWDOWN_NOTE = "many times slower per point in batches than the compiled library"


class CompilerUnavailableError(Exception):
    """No C compiler, or it failed: the caller falls back to the CasADi VM."""


def cache_root() -> Path:
    """The per-user cache folder for compiled models."""
    explicit = os.environ.get("MARYLAND_CACHE_DIR")
    if explicit:
        return Path(explicit)
    xdg = os.environ.get("XDG_CACHE_HOME")
    return (Path(xdg) if xdg else Path.home() / ".cache") / "maryland"


def cache_error(exc: OSError) -> OutputError:
    """An OS error in the build cache as one line that says it is the cache, and how to
    choose another."""
    where = f": {exc.filename}" if exc.filename else ""
    return OutputError(
        f"cannot write the build cache {cache_root()} ({exc.strerror or exc}{where}): set "
        "MARYLAND_CACHE_DIR to a folder you can write"
    )


def write_cache_file(path: Path, data: bytes) -> None:
    """``data`` into the cache file ``path``, atomically (`cache_error` if it cannot be)."""
    try:
        atomic_write_bytes(path, data)
    except OSError as exc:
        raise cache_error(exc.__cause__ if isinstance(exc.__cause__, OSError) else exc) from exc


def find_compiler() -> str | None:
    """Path of the C compiler: ``$CC`` if set, else ``cc`` or ``gcc`` on PATH."""
    for candidate in (os.environ.get("CC"), "cc", "gcc"):
        if candidate:
            found = shutil.which(candidate)
            if found:
                return found
    return None


@cache
def _compiler_identity(compiler: str) -> str:
    try:
        result = subprocess.run(
            [compiler, "--version"], capture_output=True, text=True, timeout=30, check=True
        )
    except (OSError, subprocess.SubprocessError) as exc:
        raise CompilerUnavailableError(f"{compiler} --version failed: {exc}") from exc
    return result.stdout.splitlines()[0] if result.stdout else compiler


def library_path(
    manifest: Manifest, compiler: str, flags: tuple[str, ...] = CFLAGS, name: str = LIBRARY_NAME
) -> Path:
    """Where the library ``name`` compiled from ``manifest`` by ``compiler`` with ``flags`` is."""
    key = hashlib.sha256(
        "\0".join((manifest.digest, compiler, _compiler_identity(compiler), *flags)).encode()
    ).hexdigest()[:20]
    return cache_root() / key / name


def _stamp_path(library: Path) -> Path:
    return library.with_name(library.name + ".sha256")


def is_intact(library: Path) -> bool:
    """True when ``library`` exists and matches the SHA-256 stamp written after it."""
    try:
        expected = _stamp_path(library).read_text().strip()
        return hashlib.sha256(library.read_bytes()).hexdigest() == expected
    except OSError:
        return False


@contextmanager
def _build_lock(folder: Path) -> Iterator[None]:
    try:
        handle = open(folder / ".lock", "a")
    except OSError as exc:
        raise cache_error(exc) from exc
    with handle:
        fcntl.flock(handle, fcntl.LOCK_EX)
        try:
            yield
        finally:
            fcntl.flock(handle, fcntl.LOCK_UN)


def compile_source(
    source: Path,
    library: Path,
    force: bool = False,
    flags: tuple[str, ...] = CFLAGS,
    libraries: tuple[str, ...] = ("-lm",),
) -> Path:
    """Compile C ``source`` into shared library ``library``, atomically, under a lock.

    Returns ``library`` at once when it is already intact (and not ``force``).
    ``flags`` go before the source, ``libraries`` after it.

    Raises
    ------
    CompilerUnavailableError
        No compiler found, or compilation failed (its stderr is included).
    """
    compiler = find_compiler()
    if compiler is None:
        raise CompilerUnavailableError("no C compiler found ($CC, cc, gcc)")
    if not force and is_intact(library):
        return library
    try:
        library.parent.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise cache_error(exc) from exc
    with _build_lock(library.parent):
        if not force and is_intact(library):
            return library  # another process built it while we waited
        fd, tmp_name = tempfile.mkstemp(prefix=".build-", suffix=".so", dir=library.parent)
        os.close(fd)
        # said where someone listens (the command line at a terminal): a first use's compile
        # takes seconds to a minute, and a silent wait looks like a hang
        lanes = [flag.split("=")[1] for flag in flags if flag.startswith("-DMARYLAND_LANES=")]
        build = f" ({lanes[0]} lanes)" if lanes else ""
        _log.info("compiling %s%s into the build cache (once per machine and version)",
                  source.name, build)  # fmt: skip
        try:
            result = subprocess.run(
                [compiler, *flags, "-o", tmp_name, str(source), *libraries],
                capture_output=True, text=True, timeout=600,
            )  # fmt: skip
            if result.returncode != 0:
                raise CompilerUnavailableError(
                    f"{compiler} failed on {source} (exit {result.returncode}): "
                    f"{result.stderr.strip()[-2000:]}"
                )
            digest = hashlib.sha256(Path(tmp_name).read_bytes()).hexdigest()
            os.chmod(tmp_name, 0o755)
            os.replace(tmp_name, library)
            write_cache_file(_stamp_path(library), (digest + "\n").encode())
        finally:
            Path(tmp_name).unlink(missing_ok=True)
    return library


def build_library(manifest: Manifest, force: bool = False) -> Path:
    """Compile the generated C into the cache (if needed) and return its path."""
    compiler = find_compiler()
    if compiler is None:
        raise CompilerUnavailableError("no C compiler found ($CC, cc, gcc)")
    library = library_path(manifest, compiler)
    if not force and is_intact(library):
        return library
    return compile_source(manifest.artefact(C_SOURCE), library, force)


@dataclass(frozen=True)
class LoadedModel:
    """The model's CasADi functions and how they are evaluated.

    Attributes
    ----------
    functions : dict of str to casadi.Function
        Every function of the manifest (single-point and ``<name>_map``).
    backend : Backend
        ``compiled`` (the shared library), ``baked`` or ``casadi-vm`` (fallback).
    library : Path or None
        The shared library, for ``compiled`` and ``baked``.
    manifest : Manifest
    """

    functions: dict[str, ca.Function]
    backend: Backend
    library: Path | None
    manifest: Manifest


def load_external_functions(manifest: Manifest, library: Path) -> dict[str, ca.Function]:
    """Every function of ``manifest`` from a compiled library."""
    return {name: ca.external(name, str(library)) for name in manifest.function_names}


def load_vm_functions(manifest: Manifest) -> dict[str, ca.Function]:
    """Every function of ``manifest``, evaluated by CasADi's VM (no compiler)."""
    deserializer = ca.FileDeserializer(str(manifest.artefact(SERIALISED)))
    singles = {f.name(): f for f in deserializer.unpack()}
    functions: dict[str, ca.Function] = {}
    for name in manifest.function_names:
        if name in singles:
            functions[name] = singles[name]
        else:  # "<single>_map", built exactly as the generator builds it
            functions[name] = batched(singles[name.removesuffix("_map")], manifest.batch_size)
    return functions


@cache
def load_model(backend: Backend = Backend.AUTO) -> LoadedModel:
    """Load the generated model once per process.

    Parameters
    ----------
    backend : {Backend.AUTO, Backend.COMPILED, Backend.CASADI_VM}
        ``auto`` compiles when a C compiler works and otherwise falls back to
        the CasADi VM with a warning; the other two force one path (a baked
        model is `.baked`'s).
    """
    if backend not in (Backend.AUTO, Backend.COMPILED, Backend.CASADI_VM):
        raise ValueError(f"backend = {backend!r}; valid: auto, compiled, casadi-vm")
    backend = Backend(backend)
    manifest = load_manifest()
    if backend is Backend.CASADI_VM:
        return LoadedModel(load_vm_functions(manifest), Backend.CASADI_VM, None, manifest)
    try:
        library = build_library(manifest)
        try:
            functions = load_external_functions(manifest, library)
        except RuntimeError:  # a corrupt or foreign file that passed the stamp
            library = build_library(manifest, force=True)
            functions = load_external_functions(manifest, library)
        return LoadedModel(functions, Backend.COMPILED, library, manifest)
    except CompilerUnavailableError as exc:
        if backend is Backend.COMPILED:
            raise ModelBuildError(f"cannot compile the generated model: {exc}") from exc
        warnings.warn(
            f"maryland: {exc}; evaluating the model in CasADi's virtual machine instead, "
            f"{VM_SLOWDOWN_NOTE}. Install a C compiler (gcc) for full speed.",
            RuntimeWarning,
            stacklevel=2,
        )
        return LoadedModel(load_vm_functions(manifest), Backend.CASADI_VM, None, manifest)


def _c_source(function: ca.Function) -> bytes:
    file_name = f"{function.name()}.c"
    with tempfile.TemporaryDirectory(prefix="maryland-function-") as scratch:
        generator = ca.CodeGenerator(file_name, {"with_header": False})
        generator.add(function)
        generator.generate(scratch + os.sep)
        return (Path(scratch) / file_name).read_bytes()


def compile_cached(function: ca.Function, flags: tuple[str, ...] = CFLAGS) -> ca.Function:
    """``function`` compiled with ``flags`` into the cache (content-addressed by its C and
    the flags), or itself.

    Without a working compiler the SX function is returned and evaluated by
    CasADi's VM (`load_model` has warned once).
    """
    source = _c_source(function)
    key = hashlib.sha256(source + "\0".join(flags).encode()).hexdigest()[:20]
    folder = cache_root() / "functions" / key
    source_path = folder / f"{function.name()}.c"
    if not source_path.exists():
        write_cache_file(source_path, source)
    try:
        library = compile_source(source_path, folder / LIBRARY_NAME, flags=flags)
    except CompilerUnavailableError:
        return function
    return ca.external(function.name(), str(library))
