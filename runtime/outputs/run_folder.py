"""Write a run's folder: CSV, NPZ, metrics.json, params.toml and PNG plots, atomically.

Every file is written to a temporary name in the output folder and renamed
into place, so an interrupted run never leaves a half-written result (a file
is either the previous version or the new one).

CSV/NPZ columns (SI units): ``t`` (s); ``p_x, p_y, p_z`` (m); ``p_dot_x, ...``
(m/s); ``p_ref_x, ...`` (m); ``theta_ref_1..3``, ``theta1_1..3``, ``error_1..3``
(rad, error = theta_ref - theta1); ``voltage_1..3`` (V); ``tau_1..3`` (N m);
``lam_1..3`` (N/m); ``residual`` (max |Gamma_i|, m^2); and, when the linear
single-link comparison was run, ``theta1_linear_1`` (rad).
"""

from __future__ import annotations

import io
import json
from pathlib import Path

import numpy as np

from ..fileio import atomic_write_bytes
from ..sim.result import SimulationResult

_VECTORS = ("p", "p_dot", "p_ref")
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
    if linear is not None:
        table["theta1_linear_1"] = linear
    return table


def write_results(
    result: SimulationResult,
    out_dir: Path,
    linear: np.ndarray | None = None,
    plots: bool = True,
) -> list[Path]:
    """Write ``results.csv``, ``results.npz``, ``metrics.json``, ``params.toml`` and the plots.

    ``params.toml`` (the robot of the run) lets ``maryland animate`` and the
    report redraw the run without being told which robot it was.

    Returns
    -------
    list of Path
        The files written.
    """
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    table = columns(result, linear)
    written = []

    text = io.StringIO()
    np.savetxt(
        text,
        np.column_stack(list(table.values())),
        delimiter=",",
        header=",".join(table),
        comments="",
        fmt="%.10g",
    )
    written.append(_write(out_dir / "results.csv", text.getvalue().encode()))

    binary = io.BytesIO()
    np.savez_compressed(binary, allow_pickle=False, **table)
    written.append(_write(out_dir / "results.npz", binary.getvalue()))

    metrics = {**result.metrics.record(), "settings": result.settings_record()}
    written.append(
        _write(out_dir / "metrics.json", (json.dumps(metrics, indent=2) + "\n").encode())
    )
    written.append(_write(out_dir / "params.toml", result.params.to_toml().encode()))

    if plots:
        from . import plots as plotting  # Matplotlib only when plotting

        for name, figure_bytes in plotting.render_all(result, linear).items():
            written.append(_write(out_dir / name, figure_bytes))
    return written


def _write(path: Path, data: bytes) -> Path:
    atomic_write_bytes(path, data)
    return path
