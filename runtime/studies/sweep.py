"""Parameter sweeps and Monte Carlo studies from a TOML file (``maryland sweep``).

A sweep file names a base case, a design and its factors::

    [base]
    preset = "maryland"          # or params = "robot.toml"
    trajectory = "paper"         # or a trajectory TOML file
    duration = 18.283            # s, optional
    dt = 0.001                   # s, optional
    mode = "continuous"          # controller template, optional
    voltage_limit = 24.0         # V, optional
    feedforward = "none"         # optional

    [design]
    kind = "lhs"                 # grid | random | lhs
    samples = 200
    seed = 1

    [[factor]]
    name = "m_p"                 # a parameter (a, b, d, e, r, h, s, f, m_a, m_b, m_p, I_m),
    distribution = "uniform"     # a gain (K_i, K_p, K_d), an LQR weight (Q1, Q2, Q3, R),
    low = 0.37                   # an initial error (offset_x, offset_y, offset_z, m)
    high = 0.45                  # or trajectory_scale (excursion factor)

Results go to ``sweep.csv`` (one row per variant: its inputs, ``status``
("ok" or "failed"), ``failure`` and the metrics); ``maryland sweep`` also
draws ``sweep_summary.png`` from it (`..outputs.plots.sweep_summary`). The CSV is rewritten
atomically after every group of runs, with ``sweep.json`` recording the design;
running the same file again into the same folder skips the variants already
finished (an interrupted sweep resumes), and refuses a folder holding a
different design.
"""

from __future__ import annotations

import csv
import hashlib
import io
import json
import math
import sys
import time
import tomllib
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from ..errors import ParameterError
from ..fileio import atomic_write_bytes
from ..model.params import DEFAULT_PRESET, Params
from ..sim.settings import (
    DEFAULT_DT,
    DEFAULT_FEEDFORWARD,
    DEFAULT_MODE,
    NO_VOLTAGE_LIMIT,
    PAPER_Q,
    PAPER_R,
    Controller,
    PIDGains,
    RunSettings,
)
from ..sim.single_link import SingleLinkModel, lqr_pid, paper_gains
from ..sim.trajectory import DEFAULT_TRAJECTORY, load_trajectory
from .batch import Outcome, Variant, simulate_batch
from .designs import Design

#: Variants per group (one compiled call, one rewrite of sweep.csv) unless told otherwise.
DEFAULT_SWEEP_GROUP_SIZE = 16

PARAM_FACTORS = ("a", "b", "d", "e", "r", "h", "s", "f", "m_a", "m_b", "m_p", "I_m")
GAIN_FACTORS = ("K_i", "K_p", "K_d")
WEIGHT_FACTORS = ("Q1", "Q2", "Q3", "R")
OFFSET_FACTORS = ("offset_x", "offset_y", "offset_z")
FACTOR_NAMES = (*PARAM_FACTORS, *GAIN_FACTORS, *WEIGHT_FACTORS, *OFFSET_FACTORS, "trajectory_scale")
METRIC_COLUMNS = (
    "rms_error_1", "rms_error_2", "rms_error_3", "max_error_rad", "max_abs_voltage_V",
    "max_abs_tau_Nm", "max_constraint_residual_m2",
)  # fmt: skip
_BASE_KEYS = (
    "preset",
    "params",
    "trajectory",
    "duration",
    "dt",
    "mode",
    "rate",
    "voltage_limit",
    "feedforward",
)


@dataclass(frozen=True)
class SweepSpec:
    """A parsed sweep file: the base robot and run, and the design."""

    params: Params
    settings: RunSettings
    design: Design
    text_hash: str

    @classmethod
    def from_toml(cls, path: str | Path) -> SweepSpec:
        path = Path(path)
        try:
            raw = path.read_bytes()
            data = tomllib.loads(raw.decode("utf-8"))
        except OSError as exc:
            raise ParameterError(f"cannot read sweep file {path}: {exc.strerror}") from exc
        except (tomllib.TOMLDecodeError, UnicodeDecodeError) as exc:
            raise ParameterError(f"{path}: not valid TOML: {exc}") from exc
        try:
            return cls._from_mapping(data, path.parent, hashlib.sha256(raw).hexdigest())
        except ParameterError as exc:
            raise ParameterError(f"{path}: {exc}") from exc

    @classmethod
    def _from_mapping(cls, data: dict[str, Any], folder: Path, text_hash: str) -> SweepSpec:
        for key in data:
            if key not in ("base", "design", "factor"):
                raise ParameterError(f"unknown table {key}; valid: base, design, factor")
        base = data.get("base", {})
        for key in base:
            if key not in _BASE_KEYS:
                raise ParameterError(f"unknown key base.{key}; valid: {', '.join(_BASE_KEYS)}")
        params = (
            Params.from_toml(folder / base["params"])
            if "params" in base
            else Params.preset(base.get("preset", DEFAULT_PRESET))
        )
        trajectory = load_trajectory(base.get("trajectory", DEFAULT_TRAJECTORY), folder)
        design = Design.from_mapping(data)
        for factor in design.factors:
            if factor.name not in FACTOR_NAMES:
                raise ParameterError(
                    f"factor {factor.name!r} is not sweepable; valid: {', '.join(FACTOR_NAMES)}"
                )
        gains = paper_gains(params)
        controller = Controller(
            gains,
            mode=base.get("mode", DEFAULT_MODE),
            rate=base.get("rate"),
            voltage_limit=float(base.get("voltage_limit", NO_VOLTAGE_LIMIT)),
            feedforward=base.get("feedforward", DEFAULT_FEEDFORWARD),
        )
        settings = RunSettings(
            trajectory, controller, dt=float(base.get("dt", DEFAULT_DT)),
            duration=base.get("duration"),
        )  # fmt: skip
        return cls(params, settings, design, text_hash)

    def variant(self, row: np.ndarray) -> Variant:
        """The `Variant` of one design row (columns in `Design.names` order)."""
        values = dict(zip(self.design.names, (float(v) for v in row), strict=True))
        params = self.params.replace(**{k: v for k, v in values.items() if k in PARAM_FACTORS})
        gains: PIDGains | None = None
        if any(k in values for k in WEIGHT_FACTORS):
            Q = [values.get(f"Q{i}", PAPER_Q[i - 1]) for i in (1, 2, 3)]
            model = SingleLinkModel.from_params(params)
            gains = lqr_pid(model, Q=Q, R=values.get("R", PAPER_R)).gains
        if any(k in values for k in GAIN_FACTORS):
            base = gains or self.settings.controller.gains
            gains = PIDGains(*(values.get(k, getattr(base, k)) for k in GAIN_FACTORS))
        offset = tuple(values.get(k, 0.0) for k in OFFSET_FACTORS)
        scale = values.get("trajectory_scale", 1.0)
        return Variant(params, gains, (offset[0], offset[1], offset[2]), scale)


def _row(index: int, names: list[str], inputs: np.ndarray, outcome: Outcome) -> dict[str, object]:
    row: dict[str, object] = {"variant": index, **dict(zip(names, inputs.tolist(), strict=True))}
    row["status"] = "ok" if outcome.ok else "failed"
    row["failure"] = outcome.failure or ""
    metrics = outcome.metrics
    if metrics is None:
        row.update(dict.fromkeys(METRIC_COLUMNS, math.nan))
        return row
    row.update({f"rms_error_{i + 1}": metrics.rms_error_rad[i] for i in range(3)})
    row["max_error_rad"] = max(metrics.max_error_rad)
    row["max_abs_voltage_V"] = metrics.max_abs_voltage_V
    row["max_abs_tau_Nm"] = metrics.max_abs_tau_Nm
    row["max_constraint_residual_m2"] = metrics.max_constraint_residual_m2
    return row


def _csv_bytes(rows: list[dict[str, object]], columns: list[str]) -> bytes:
    text = io.StringIO()
    writer = csv.DictWriter(text, fieldnames=columns, lineterminator="\n")
    writer.writeheader()
    writer.writerows(sorted(rows, key=lambda r: int(r["variant"])))  # type: ignore[call-overload]
    return text.getvalue().encode()


def _finished_rows(out_dir: Path, design_hash: str) -> list[dict[str, object]]:
    record = out_dir / "sweep.json"
    table = out_dir / "sweep.csv"
    if not record.exists():
        return []
    try:
        saved = json.loads(record.read_text())
    except ValueError as exc:
        raise ParameterError(
            f"{record} is not a sweep record ({exc}): delete the folder or use another"
        ) from exc
    if saved.get("design_hash") != design_hash:
        held = str(saved.get("design_hash", "?"))[:12]
        raise ParameterError(
            f"{out_dir} holds results of a different sweep (design hash {held}...): "
            "use another --out folder or delete it"
        )
    if not table.exists():
        return []
    with table.open(newline="") as handle:
        return list(csv.DictReader(handle))


def run_sweep(
    spec: SweepSpec,
    out_dir: Path,
    group_size: int = DEFAULT_SWEEP_GROUP_SIZE,
    progress: Callable[[int, int, float], None] | None = None,
    scheduler: str | None = None,
    threads: int | None = None,
) -> Path:
    """Run (or resume) a sweep; returns the path of ``sweep.csv``.

    Parameters
    ----------
    scheduler : str, optional
        Address of a Dask scheduler (``tcp://host:port``): groups run on its
        workers. Default: here, the groups' runs threaded over the cores.
    threads : int, optional
        Local runs only: threads per group (default one per core).
    """
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    table = spec.design.table()
    names = spec.design.names
    columns = ["variant", *names, "status", "failure", *METRIC_COLUMNS]
    design_hash = hashlib.sha256(
        json.dumps({"file": spec.text_hash, "table": table.tolist()}).encode()
    ).hexdigest()
    rows = _finished_rows(out_dir, design_hash)
    done = {int(str(r["variant"])) for r in rows}
    atomic_write_bytes(
        out_dir / "sweep.json",
        (
            json.dumps(
                {"design_hash": design_hash, "variants": len(table), "factors": names}, indent=2
            )
            + "\n"
        ).encode(),
    )
    todo = [i for i in range(len(table)) if i not in done]
    groups = [todo[begin : begin + group_size] for begin in range(0, len(todo), group_size)]
    results: Iterator[list[dict[str, object]]]
    if scheduler is None:
        results = (evaluate_group(spec, names, table[group], group, threads) for group in groups)
    else:
        results = _distributed_results(scheduler, spec, names, table, groups)
    start = time.perf_counter()
    for group_rows in results:
        rows.extend(group_rows)
        atomic_write_bytes(out_dir / "sweep.csv", _csv_bytes(rows, columns))
        if progress is not None:
            progress(len(rows), len(table), time.perf_counter() - start)
    if not todo:
        atomic_write_bytes(out_dir / "sweep.csv", _csv_bytes(rows, columns))
    return out_dir / "sweep.csv"


def evaluate_group(
    spec: SweepSpec,
    names: list[str],
    inputs: np.ndarray,
    indices: list[int],
    threads: int | None = None,
) -> list[dict[str, object]]:
    """Run the design rows ``inputs`` (variant numbers ``indices``); their result rows.

    The unit of work both locally and on a Dask worker, so results are the
    same wherever it runs.
    """
    outcomes = simulate_batch(
        [spec.variant(row) for row in inputs], spec.settings, group_size=len(indices),
        threads=threads,
    )  # fmt: skip
    return [_row(i, names, row, o) for i, row, o in zip(indices, inputs, outcomes, strict=True)]


def _distributed_results(
    scheduler: str, spec: SweepSpec, names: list[str], table: np.ndarray, groups: list[list[int]]
) -> Iterator[list[dict[str, object]]]:
    """Groups evaluated on a Dask cluster, yielded as they finish.

    Each task runs one group with one thread (the workers are the parallelism);
    workers use the installed package and build the model into their own cache.
    """
    from distributed import Client, as_completed

    with Client(scheduler) as client:
        shared = client.scatter(spec, broadcast=True)
        futures = [
            client.submit(evaluate_group, shared, names, table[group], group, 1, pure=False)
            for group in groups
        ]
        for future in as_completed(futures):
            yield future.result()


def print_progress(done: int, total: int, elapsed: float) -> None:
    """A one-line progress bar on stderr."""
    width = 30
    filled = int(width * done / max(total, 1))
    sys.stderr.write(
        f"\r[{'#' * filled}{'.' * (width - filled)}] {done}/{total} variants, {elapsed:.1f} s"
    )
    if done >= total:
        sys.stderr.write("\n")
    sys.stderr.flush()
