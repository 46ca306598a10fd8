"""Atomic file writes (a reader sees the old file or the new one, never half of one), the
check that an output folder can be written before any work is done, the records that mark
a folder as one run's or one sweep's, strict JSON (`json_bytes`), a TOML string
(`toml_string`) and the reading of a user's TOML file (`read_toml`)."""

from __future__ import annotations

import contextlib
import csv
import json
import math
import os
import re
import tempfile
import tomllib
from collections.abc import Iterator, Mapping
from pathlib import Path
from typing import Any

import numpy as np

from .errors import OutputError, ParameterError

#: The manifest that marks a folder as one run's (`.outputs.run_folder`), and the record that
#: marks one as a sweep's (`.studies.sweep_store`): neither writes into the other's folder.
RUN_RECORD = "run.json"
SWEEP_RECORD = "sweep.json"
#: The manifest of ``export-c``'s files in its folder: its own, so that an export beside a
#: run (or a run beside an export) replaces only what it wrote itself.
EXPORT_RECORD = "export.json"
#: How the JSON files write a float that JSON has no number for.
JSON_NON_FINITE = {"inf": "inf", "-inf": "-inf", "nan": None}


def toml_string(text: str) -> str:
    """``text`` as a TOML basic string, quotes, backslashes and control characters escaped
    (JSON's escapes are TOML's)."""
    return json.dumps(text)


def read_toml(path: Path, what: str) -> dict[str, Any]:
    """The parsed TOML file ``path``, a ``what`` file (e.g. "parameter").

    Raises
    ------
    ParameterError
        One line naming the file: it cannot be read (the OS's reason), is not
        UTF-8 (where), or is not TOML (TOML's reason).
    """
    try:
        raw = path.read_bytes()
    except OSError as exc:
        raise ParameterError(f"cannot read {what} file {path}: {exc.strerror}") from exc
    try:
        return tomllib.loads(raw.decode("utf-8"))
    except UnicodeDecodeError as exc:
        raise ParameterError(
            f"{what} file {path} is not UTF-8 text (byte {raw[exc.start]:#04x} at offset "
            f"{exc.start}); save it as UTF-8"
        ) from exc
    except tomllib.TOMLDecodeError as exc:
        raise ParameterError(f"{path}: not valid TOML: {exc}") from exc


def read_csv(path: Path, what: str) -> tuple[list[str], list[tuple[int, list[str]]]]:
    """The header (names stripped) and the data rows, each with its line number, of the
    CSV file ``path``, a ``what`` file (e.g. "log"); blank rows are skipped.

    Raises
    ------
    ParameterError
        One line naming the file: it cannot be read (the OS's reason), is not UTF-8, or is
        empty.
    """
    try:
        text = path.read_text(encoding="utf-8")
    except OSError as exc:
        raise ParameterError(f"cannot read {what} file {path}: {exc.strerror}") from exc
    except UnicodeDecodeError as exc:
        raise ParameterError(f"{what} file {path} is not UTF-8 text; save it as UTF-8") from exc
    lines = list(csv.reader(text.splitlines()))
    if not lines:
        raise ParameterError(f"{path}: the {what} file is empty; it needs a header and rows")
    rows = [
        (k, cells) for k, cells in enumerate(lines[1:], start=2) if any(c.strip() for c in cells)
    ]
    return [name.strip() for name in lines[0]], rows


def csv_numbers(
    path: Path, header: list[str], rows: list[tuple[int, list[str]]], columns: tuple[str, ...]
) -> np.ndarray:
    """The ``columns`` (each in ``header``) of ``rows`` (`read_csv`'s) as finite floats,
    shape (len(rows), len(columns)).

    Raises
    ------
    ParameterError
        A cell that is not a finite number, named by its row, line and column.
    """
    where = [header.index(name) for name in columns]
    data = np.empty((len(rows), len(columns)))
    for row, (line, cells) in enumerate(rows):
        for j, (name, column) in enumerate(zip(columns, where, strict=True)):
            text = cells[column] if column < len(cells) else ""
            try:
                value = float(text)
            except ValueError:
                value = math.nan
            if not math.isfinite(value):
                raise ParameterError(
                    f"{path}: row {row + 1} (line {line}), column {name}: {text.strip()!r} "
                    "is not a finite number"
                )
            data[row, j] = value
    return data


def json_bytes(value: Any) -> bytes:
    """``value`` as strict JSON (RFC 8259), indented, with a final newline.

    JSON has no infinity or NaN: +-inf is written as the string ``"inf"`` or
    ``"-inf"`` (e.g. ``"voltage_limit_V": "inf"``, no limit) and NaN as
    ``null`` (`JSON_NON_FINITE`), so that strict readers (jq, JavaScript,
    ``json.loads(..., parse_constant=...)``) read every file.
    """
    return (json.dumps(_finite_json(value), indent=2, allow_nan=False) + "\n").encode()


def _finite_json(value: Any) -> Any:
    if isinstance(value, float) and not math.isfinite(value):
        return JSON_NON_FINITE[str(value)]
    if isinstance(value, dict):
        return {key: _finite_json(item) for key, item in value.items()}
    if isinstance(value, list | tuple):
        return [_finite_json(item) for item in value]
    return value


def _current_umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


@contextlib.contextmanager
def atomic_output(path: Path, mode: int = 0o666) -> Iterator[Path]:
    """A temporary path beside ``path`` for a writer that needs a file name.

    On a clean exit the temporary file is fsynced and renamed over ``path``
    (atomic on POSIX) with ``mode`` less the umask, like a plain ``open``; on
    an error it is removed and ``path`` is left as it was. An OS error (disk
    full, read-only folder) becomes an `OutputError` naming ``path``.
    """
    path = Path(path)
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=path.suffix, dir=path.parent)
        os.close(fd)
    except OSError as exc:
        raise _output_error(path, exc) from exc
    try:
        yield Path(tmp)
        with open(tmp, "rb") as handle:
            os.fsync(handle.fileno())
        os.chmod(tmp, mode & ~_current_umask())
        os.replace(tmp, path)
    except BaseException as exc:
        Path(tmp).unlink(missing_ok=True)
        if isinstance(exc, OSError) and not isinstance(exc, OutputError):
            raise _output_error(path, exc) from exc  # the final name, not the temporary one
        raise


def _output_error(path: Path, exc: OSError) -> OutputError:
    return OutputError(f"cannot write {path}: {exc.strerror or exc}")


def is_write_temporary(candidate: Path, name: str) -> bool:
    """Whether ``candidate`` is a temporary `atomic_output` made for a file called ``name``
    (an interrupted write's leftover), not a file of the user's such as an editor's
    ``.name.swp``: ``.name.`` + mkstemp's 8 characters + ``name``'s suffix."""
    suffix = re.escape(Path(name).suffix)
    return re.fullmatch(rf"\.{re.escape(name)}\.[a-z0-9_]{{8}}{suffix}", candidate.name) is not None


def atomic_write_bytes(path: Path, data: bytes, mode: int = 0o666) -> None:
    """Write ``data`` to ``path`` through a temporary file in the same folder (`atomic_output`).

    An interrupted write leaves the previous content in place.
    """
    with atomic_output(path, mode) as tmp:
        tmp.write_bytes(data)


def writable_folder(path: str | Path, option: str = "--out") -> Path:
    """Check that ``path`` is, or can become, a folder that takes files; creates nothing.

    A missing folder is judged by the nearest folder above it that exists
    (where it would be created), so a run that fails leaves nothing behind.

    Raises
    ------
    OutputError
        ``path`` (or a folder above it) is a file, or the folder cannot be
        written to (with the OS's reason); ``option`` names where the path
        came from.
    """
    path = Path(path)
    existing = path
    while not existing.exists() and existing != existing.parent:
        existing = existing.parent
    if not existing.is_dir():
        where = f"{option} {path}" + ("" if existing == path else f": {existing}")
        raise OutputError(f"{where} is a file, not a folder: choose a folder")
    try:
        with tempfile.TemporaryFile(dir=existing):
            pass
    except OSError as exc:
        raise OutputError(f"cannot write to {option} {path}: {exc.strerror or exc}") from exc
    return path


def writable_file(path: str | Path, option: str = "--out", example: str | Path = "") -> Path:
    """Check that ``path`` can be written as one file: not a folder, and its folder is, or
    can become, one that takes files (`writable_folder`); creates nothing.

    Raises
    ------
    OutputError
        ``path`` is a folder (``example`` names a file to give instead), or its folder
        cannot take it.
    """
    path = Path(path)
    if path.is_dir():
        instead = f" (--out {path / example})" if example else ""
        raise OutputError(f"{option} {path} is a folder: give the file's name{instead}")
    writable_folder(path.parent, option=f"{option} {path}: the folder")
    return path


#: A template's fields, as its text marks them: @NAME@ (capitals, digits, underscores).
_FIELD = re.compile(r"@([A-Z][A-Z0-9_]*)@")


def template(beside: str, name: str) -> str:
    """The text of the template ``name`` in the ``templates`` folder beside the module file
    ``beside`` (the module's ``__file__``): C that its generator fills in."""
    return (Path(beside).parent / "templates" / name).read_text(encoding="utf-8")


def filled(text: str, fields: Mapping[str, object]) -> str:
    """``text`` with each ``@NAME@`` replaced by ``str(fields[NAME])``, in one pass. The
    names must be those of the text's fields, no more and no fewer (a `ValueError`
    names the others: a template and its generator out of step)."""
    wanted = set(_FIELD.findall(text))
    if wanted != set(fields):
        odd = sorted(wanted ^ set(fields))
        raise ValueError(f"template fields {odd} are in one of the template and its values only")
    return _FIELD.sub(lambda match: str(fields[match.group(1)]), text)
