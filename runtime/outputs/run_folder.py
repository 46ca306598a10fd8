"""A run's folder: its files written atomically, and a manifest of what belongs to the run.

Files: ``results.csv``, ``results.npz``, ``metrics.json``, ``params.toml``,
the PNG plots, ``report.html`` when asked for, and the animation ``maryland
animate`` adds later. ``run.json`` (`MANIFEST`) lists them with their SHA-256,
the settings' hash, the package version and the command line.

So that a folder never mixes two runs unnoticed, a run is committed in order:

1. the previous manifest is read (a file it does not list, the user's, is
   never touched); if this run would write a file that was changed since the
   manifest listed it (its digest differs: edited by hand), or one the
   manifest does not list, the run is refused before any work, unless ``force``;
2. the manifest is rewritten with status ``writing``, listing the previous
   run's files (with their digests) and this run's (digest null: being
   written);
3. every file is written to a temporary name and renamed into place;
4. the previous run's files that this run did not write are removed, unless
   one was changed since that run wrote it: then it is the user's now, kept,
   and a warning says so;
5. the manifest is rewritten with status ``complete`` and this run's files.

An interrupted run leaves status ``writing`` behind (a reader can tell) and
the next run into the folder cleans up after it, its temporary files too.
Commits are serialised by a lock on the folder: two runs into one folder at
once leave the last to finish, whole.

CSV/NPZ columns (SI units): ``t`` (s); ``p_x, p_y, p_z`` (m); ``p_dot_x, ...``
(m/s); ``p_ref_x, ...`` (m); ``position_error_x, ...`` (p_ref - p, m);
``theta_ref_1..3``, ``theta1_1..3``, ``error_1..3`` (rad, error = theta_ref -
theta1); ``voltage_1..3`` (V); ``tau_1..3`` (N m); ``lam_1..3`` (N/m);
``residual`` (max |Gamma_i|, m^2); with the discrete controller
``theta1_measured_1..3`` (rad, the angles it read: noise and encoder counts, held between
samples); and, when the linear single-link comparison was run, ``theta1_linear_1``
(rad).
"""

from __future__ import annotations

import contextlib
import datetime
import fcntl
import glob
import hashlib
import io
import json
import os
import warnings
import zipfile
from collections.abc import Iterable, Iterator, Mapping
from pathlib import Path

import numpy as np

from ..errors import OutputError
from ..fileio import (
    RUN_RECORD,
    SWEEP_RECORD,
    atomic_write_bytes,
    is_write_temporary,
    json_bytes,
    writable_folder,
)
from ..sim.execution.result import SimulationResult
from ..version import PACKAGE_VERSION

#: The manifest of a run folder.
MANIFEST = RUN_RECORD
#: Written by a run that is committing its files; ``complete`` once it has.
WRITING, COMPLETE = "writing", "complete"

_VECTORS = ("p", "p_dot", "p_ref", "position_error")
_JOINTS = ("theta_ref", "theta1", "error", "voltage", "tau", "lam")


def columns(result: SimulationResult, linear: np.ndarray | None = None) -> dict[str, np.ndarray]:
    """The result as named 1-D columns (the CSV/NPZ layout), shape (N + 1,) each."""
    table: dict[str, np.ndarray] = {"t": result.t}
    for name in _VECTORS:
        for axis, values in zip("xyz", getattr(result, name).T, strict=True):
            table[f"{name}_{axis}"] = values
    for name in _JOINTS:
        for limb, values in enumerate(getattr(result, name).T, start=1):
            table[f"{name}_{limb}"] = values
    table["residual"] = result.residual
    if result.settings.controller_rate is not None:  # what a real robot's log holds
        for limb, values in enumerate(result.measured_theta1().T, start=1):
            table[f"theta1_measured_{limb}"] = values
    if linear is not None:
        table["theta1_linear_1"] = linear
    return table


def settings_hash(result: SimulationResult) -> str:
    """A short hash of what ran: the settings' record and the robot's parameters."""
    what = {"settings": result.settings_record(), "params": result.params.vector().tolist()}
    text = json.dumps(what, sort_keys=True, default=str)
    return hashlib.sha256(text.encode()).hexdigest()[:16]


#: The data files of a run, always written (``results.csv`` unless asked not to).
CSV_FILE, DATA_FILES = "results.csv", ("results.csv", "results.npz", "metrics.json", "params.toml")
#: The plots' files (`.plots.render_all`'s names) and the report's.
PLOT_FILES = (
    "trajectory_xyz.png", "position_error.png", "theta11_desired.png", "theta11_tracking.png",
    "joint_errors.png", "voltages.png", "torques.png",
)  # fmt: skip
REPORT_FILE = "report.html"


def run_file_names(csv: bool = True, plots: bool = True, report: bool = False) -> list[str]:
    """The files `write_results` writes with these choices (the manifest aside): known
    before the run, so that a folder that cannot take them is refused before any work."""
    data = [name for name in DATA_FILES if csv or name != CSV_FILE]
    return [*data, *(PLOT_FILES if plots else ()), *((REPORT_FILE,) if report else ())]


def csv_bytes(table: Mapping[str, np.ndarray]) -> bytes:
    """``table``'s columns as CSV: a header of the names, each value as the shortest text
    that reads back to the same double (pyarrow's writer: a million rows in seconds, where
    NumPy's savetxt formats row by row in Python)."""
    import pyarrow as pa
    import pyarrow.csv as pa_csv

    sink = pa.BufferOutputStream()
    sink.write((",".join(table) + "\n").encode())  # pyarrow quotes a header it writes
    options = pa_csv.WriteOptions(include_header=False, quoting_style="none")
    pa_csv.write_csv(pa.table(dict(table)), sink, options)
    return sink.getvalue().to_pybytes()


#: zlib's level for results.npz: the fastest (a 1e6-step run's in 1.9 s, where
#: savez_compressed's default takes 5.8 s, for 8 % more bytes).
NPZ_COMPRESSION = 1


def npz_bytes(table: Mapping[str, np.ndarray]) -> bytes:
    """``table``'s columns as a compressed NPZ (what ``np.load`` reads; an array each)."""
    binary = io.BytesIO()
    with zipfile.ZipFile(binary, "w", zipfile.ZIP_DEFLATED, compresslevel=NPZ_COMPRESSION) as npz:
        for name, values in table.items():
            with npz.open(f"{name}.npy", "w", force_zip64=True) as member:
                np.lib.format.write_array(member, np.asanyarray(values), allow_pickle=False)
    return binary.getvalue()


def result_files(
    result: SimulationResult, linear: np.ndarray | None = None, csv: bool = True
) -> dict[str, bytes]:
    """The data files of a run: file name -> bytes (`DATA_FILES`: CSV unless ``csv`` is
    False, NPZ, metrics.json, params.toml)."""
    table = columns(result, linear)
    metrics = {**result.metrics.record(), "settings": result.settings_record()}
    files = {CSV_FILE: csv_bytes(table)} if csv else {}
    return {
        **files,
        "results.npz": npz_bytes(table),
        "metrics.json": json_bytes(metrics),
        # the robot of the run: `maryland animate` and the report redraw it from here
        "params.toml": result.params.to_toml().encode(),
    }


class RunFolder:
    """The output folder of one run (``--out``).

    Parameters
    ----------
    path : Path
        The folder; created by `prepare`.
    manifest : str
        The manifest's name: what it lists is this writer's (`MANIFEST` for a run, another
        for another writer sharing the folder: ``export-c``'s files beside a run's).
    """

    def __init__(self, path: str | Path, manifest: str = MANIFEST) -> None:
        self.path = Path(path)
        self.manifest = manifest

    def prepare(self, names: Iterable[str] = DATA_FILES, force: bool = False) -> None:
        """Check, before any work, that the folder can take a run that writes ``names``.

        Parameters
        ----------
        names : iterable of str
            The files the run will write (known before the work: the data files).
        force : bool
            Replace files changed by hand (or not the folder's run's) instead of refusing.

        Raises
        ------
        OutputError
            The path is a file, the folder holds a sweep, its manifest is not
            one, or it cannot be created or written to (the OS's reason); without
            ``force``, a file the previous run wrote was changed since (edited by hand),
            or a file the run would write is there but not the folder's run's.
        """
        if (self.path / SWEEP_RECORD).exists():
            raise OutputError(
                f"--out {self.path} holds a sweep ({SWEEP_RECORD}): choose another folder"
            )
        previous = self._previous()  # a manifest that cannot be read is refused now
        writable_folder(self.path)
        if not force:
            self._refuse_to_replace(previous, names)

    def _refuse_to_replace(self, previous: Mapping[str, str | None], names: Iterable[str]) -> None:
        """Refuse a run that would replace a file nobody asked it to: one of ``names`` that
        was changed after the run that wrote it, or that the folder's run did not write.
        (A changed file the run does not write is kept: `_remove_stale`.)"""
        names = list(names)
        edited = [name for name in names if self._changed(name, previous.get(name))]
        foreign = [name for name in names if name not in previous and (self.path / name).exists()]
        if edited or foreign:
            why = (
                f"{', '.join(edited)} changed since maryland wrote "
                f"{'them' if len(edited) > 1 else 'it'} (by hand?)"
                if edited
                else f"{', '.join(foreign)} {'are' if len(foreign) > 1 else 'is'} not a run's"
            )
            raise OutputError(
                f"--out {self.path}: {why}, and this run would replace "
                f"{'them' if len(edited or foreign) > 1 else 'it'}: move "
                f"{'them' if len(edited or foreign) > 1 else 'it'} away, choose another --out, "
                "or give --force to replace"
            )

    def _changed(self, name: str, digest: str | None) -> bool:
        """Whether the previous run's file ``name`` is there and differs from what it wrote."""
        path = self.path / name
        return (
            digest is not None
            and path.exists()
            and hashlib.sha256(path.read_bytes()).hexdigest() != digest
        )

    def commit(
        self,
        files: Mapping[str, bytes],
        settings: str,
        command: str | None = None,
        force: bool = False,
    ) -> list[Path]:
        """Write ``files`` (name -> bytes) as this folder's run, replacing the previous one.

        Parameters
        ----------
        files : mapping of str to bytes
        settings : str
            The run's `settings_hash`.
        command : str, optional
            The command line that reproduces the run.
        force : bool
            Replace files changed by hand, or not the folder's run's (else refused: `prepare`).

        Returns
        -------
        list of Path
            The files written, in the order given (the manifest last).
        """
        self.prepare((), force)  # the refusal is checked under the lock, once
        self.path.mkdir(parents=True, exist_ok=True)
        with self._lock():
            return self._commit(files, settings, command, force)

    def _commit(
        self, files: Mapping[str, bytes], settings: str, command: str | None, force: bool
    ) -> list[Path]:
        previous = self._previous()  # name -> SHA-256 (None: an interrupted run's)
        if not force:  # again under the lock: another process may have written meanwhile
            self._refuse_to_replace(previous, files)
        for name in {*previous, *files, self.manifest}:  # an interrupted write's temporaries
            for leftover in self.path.glob(f".{glob.escape(name)}.*"):
                if is_write_temporary(leftover, name):  # not an editor's .name.swp
                    leftover.unlink(missing_ok=True)
        record = {
            "maryland_version": PACKAGE_VERSION,
            "settings_hash": settings,
            "command": command,
            "working_directory": os.getcwd(),
            "written_at": datetime.datetime.now(datetime.UTC).isoformat(timespec="seconds"),
        }
        pending = {**previous, **dict.fromkeys(files)}
        self._write_manifest({**record, "status": WRITING, "files": dict(sorted(pending.items()))})
        written = [self._write(name, data) for name, data in files.items()]
        for name, digest in previous.items():
            if name not in files:
                self._remove_stale(name, digest)
        digests = {name: hashlib.sha256(data).hexdigest() for name, data in files.items()}
        self._write_manifest({**record, "status": COMPLETE, "files": digests})
        return [*written, self.path / self.manifest]

    @contextlib.contextmanager
    def _lock(self) -> Iterator[None]:
        """Hold the folder for one run's commit (flock on the folder itself: no lock file).
        Two runs into one folder at once commit one after the other: the folder holds the
        last to finish, whole, never a mix."""
        handle = os.open(self.path, os.O_RDONLY)
        try:
            fcntl.flock(handle, fcntl.LOCK_EX)
            yield
        finally:
            os.close(handle)  # releases the lock

    def add(self, name: str, path: Path) -> None:
        """List ``path`` (a file just written in this folder, e.g. the animation) as part
        of the folder's run, so the next run into the folder replaces it too."""
        manifest = self._read_manifest()
        if manifest is None or Path(path).resolve().parent != self.path.resolve():
            return  # no run to add it to, or written elsewhere
        digest = hashlib.sha256(Path(path).read_bytes()).hexdigest()
        manifest["files"] = dict(sorted({**manifest["files"], name: digest}.items()))
        self._write_manifest(manifest)

    def _previous(self) -> dict[str, str | None]:
        """The files the folder's previous run wrote, name -> SHA-256 (none without a manifest)."""
        manifest = self._read_manifest()
        return {} if manifest is None else dict(manifest["files"])

    def _remove_stale(self, name: str, digest: str | None) -> None:
        """Remove a previous run's file, unless it was changed after that run wrote it:
        then it is the user's, kept, and a warning says so."""
        path = self.path / name
        if not path.exists():
            return
        if self._changed(name, digest):
            warnings.warn(
                f"{path} was changed after the run that wrote it: kept (this run does not "
                "write it, so it is not this run's)",
                stacklevel=3,
            )
            return
        path.unlink()

    def _read_manifest(self) -> dict | None:
        path = self.path / self.manifest
        if not path.exists():
            return None
        try:
            manifest = json.loads(path.read_text())
            files = manifest["files"]
            if not isinstance(files, dict) or any(
                not isinstance(name, str) or Path(name).name != name or name == self.manifest
                or not (digest is None or isinstance(digest, str))
                for name, digest in files.items()
            ):  # fmt: skip
                raise ValueError("its files are not names in the folder")
        except (OSError, ValueError, KeyError, TypeError) as exc:
            raise OutputError(
                f"{path} is not a run manifest ({exc}): move it away or choose another --out"
            ) from exc
        return manifest

    def _write_manifest(self, manifest: dict) -> None:
        self._write(self.manifest, json_bytes(manifest))

    def _write(self, name: str, data: bytes) -> Path:
        path = self.path / name
        atomic_write_bytes(path, data)
        return path


def write_results(
    result: SimulationResult,
    out_dir: str | Path,
    linear: np.ndarray | None = None,
    plots: bool = True,
    report: bool = False,
    command: str | None = None,
    csv: bool = True,
    force: bool = False,
) -> list[Path]:
    """Write a run's folder (`RunFolder.commit`): data files, plots, optionally the report.

    Parameters
    ----------
    linear : ndarray, shape (N + 1,), rad, optional
        The linear single-link model's theta11, drawn beside the nonlinear one.
    plots : bool
        The PNG plots (`.plots.render_all`).
    report : bool
        ``report.html`` (`.report.render_report`), with the plots if drawn.
    command : str, optional
        The command line that reproduces the run (manifest and report).
    csv : bool
        ``results.csv`` too (the NPZ holds the same columns).
    force : bool
        Replace files changed by hand since the folder's run wrote them, or not its run's
        (else `OutputError`, nothing written).

    Returns
    -------
    list of Path
        The files written, the manifest last.
    """
    folder = RunFolder(out_dir)
    folder.prepare(run_file_names(csv, plots, report), force)  # before drawing anything
    files = result_files(result, linear, csv)
    pictures: dict[str, bytes] = {}
    if plots:
        from .plots import render_all  # Matplotlib only when plotting

        pictures = render_all(result, linear)
        files.update(pictures)
    if report:
        from .report import render_report

        files[REPORT_FILE] = render_report(result, pictures, command).encode()
    return folder.commit(files, settings_hash(result), command, force)
