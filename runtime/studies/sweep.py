"""Parameter sweeps and Monte Carlo studies from a TOML file (``maryland sweep``).

A sweep file names a base case, a design and its factors::

    [base]
    preset = "maryland"          # or params = "robot.toml"
    trajectory = "paper"         # or a trajectory TOML file
    duration = 18.283            # s, optional
    dt = 0.001                   # s, optional; "auto": the largest stable, accurate step
                                 # for the base case and the design's extreme variants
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
import dataclasses
import hashlib
import io
import json
import math
import sys
import time
import tomllib
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from ..errors import MarylandError, ParameterError
from ..fileio import atomic_write_bytes
from ..model.params import DEFAULT_PRESET, PARAM_NAMES, Params
from ..model.robot import Robot
from ..sim.run_inputs import ReferenceInputs
from ..sim.settings import (
    AUTO_STEP,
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
from ..sim.step_choice import StepChoice, choose_step
from ..sim.trajectory import DEFAULT_TRAJECTORY, load_trajectory
from .batch import (
    DEFAULT_GROUP_SIZE,
    BatchResult,
    ReferenceKey,
    Variant,
    VariantTable,
    simulate_table,
    variant_settings,
)
from .designs import Design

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
    """A parsed sweep file: the base robot and run, and the design.

    ``references`` keeps the reference inputs computed so far, so that the
    groups of a sweep share them (one per distinct geometry); it travels
    empty to Dask workers, which fill their own.
    """

    params: Params
    settings: RunSettings
    design: Design
    text_hash: str
    step_choice: StepChoice | None = None
    references: dict[ReferenceKey, ReferenceInputs | MarylandError] = field(
        default_factory=dict, compare=False, repr=False
    )

    @classmethod
    def from_toml(cls, path: str | Path, dt: float | str | None = None) -> SweepSpec:
        """Parse and check a sweep file; ``dt`` (s, or ``"auto"``) overrides its ``base.dt``."""
        path = Path(path)
        try:
            raw = path.read_bytes()
            data = tomllib.loads(raw.decode("utf-8"))
        except OSError as exc:
            raise ParameterError(f"cannot read sweep file {path}: {exc.strerror}") from exc
        except (tomllib.TOMLDecodeError, UnicodeDecodeError) as exc:
            raise ParameterError(f"{path}: not valid TOML: {exc}") from exc
        if dt is not None:
            data.setdefault("base", {})["dt"] = dt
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
        step = base.get("dt", DEFAULT_DT)
        if step != AUTO_STEP and (isinstance(step, bool) or not isinstance(step, int | float)):
            raise ParameterError(f"base.dt = {step!r} must be a step in s or {AUTO_STEP!r}")
        settings = RunSettings(
            trajectory, controller, dt=DEFAULT_DT if step == AUTO_STEP else float(step),
            duration=base.get("duration"),
        )  # fmt: skip
        spec = cls(params, settings, design, text_hash)
        return spec.with_automatic_step() if step == AUTO_STEP else spec

    def with_automatic_step(self) -> SweepSpec:
        """This sweep with the step `choose_step` gives for its base case and for the
        design's extreme variants (the rows where a factor takes its least and its
        greatest value): the smallest of them, so that no variant gets an unstable one.
        Extreme variants that cannot run at all (their trajectory leaves the
        workspace) are left to fail in the sweep."""
        table = self.design.table()
        rows = {int(k) for column in table.T for k in (np.argmin(column), np.argmax(column))}
        cases = [(self.params, self.settings)]
        for k in sorted(rows):
            variant = self.variant(table[k])
            cases.append((variant.params, variant_settings(variant, self.settings)))
        choices = [choose_step(Robot(cases[0][0]), cases[0][1])]  # the base case must run
        for params, settings in cases[1:]:
            try:
                choices.append(choose_step(Robot(params), settings))
            except MarylandError:
                continue  # a variant that cannot run fails in the sweep, with its reason
        smallest = min(choices, key=lambda choice: choice.dt)
        return dataclasses.replace(
            self, settings=dataclasses.replace(self.settings, dt=smallest.dt), step_choice=smallest
        )

    def variant(self, row: np.ndarray) -> Variant:
        """The `Variant` of one design row (columns in `Design.names` order)."""
        table = self.variant_table(row[None, :])
        params = Params.from_vector(table.params[0], self.params.name)
        gains = None
        if table.gains is not None and not np.isnan(table.gains[0]).all():
            gains = PIDGains(*table.gains[0])
        offset = table.initial_offset[0] if table.initial_offset is not None else np.zeros(3)
        return Variant(params, gains, (offset[0], offset[1], offset[2]), table.scales()[0])

    def variant_table(self, rows: np.ndarray) -> VariantTable:
        """The variants of design rows ``rows`` (n, factors) as arrays, column by column.

        LQR weights become gains one row at a time (python-control's Riccati
        solver); everything else is array arithmetic.
        """
        columns = dict(zip(self.design.names, np.asarray(rows, dtype=float).T, strict=True))
        n = rows.shape[0]
        params = np.tile(self.params.vector(), (n, 1))
        for name in PARAM_FACTORS:
            if name in columns:
                params[:, PARAM_NAMES.index(name)] = columns[name]
        gains = None
        if any(k in columns for k in WEIGHT_FACTORS):
            Q = np.column_stack(
                [columns.get(f"Q{i}", np.full(n, PAPER_Q[i - 1])) for i in (1, 2, 3)]
            )
            R = columns.get("R", np.full(n, PAPER_R))
            gains = np.array([self._weights_gains(params[k], Q[k], R[k]) for k in range(n)])
        if any(k in columns for k in GAIN_FACTORS):
            if gains is None:
                gains = np.tile(self.settings.controller.gains.as_array(), (n, 1))
            for k, name in enumerate(GAIN_FACTORS):
                if name in columns:
                    gains[:, k] = columns[name]
        offsets = None
        if any(k in columns for k in OFFSET_FACTORS):
            offsets = np.column_stack([columns.get(k, np.zeros(n)) for k in OFFSET_FACTORS])
        return VariantTable(
            params, gains, offsets, columns.get("trajectory_scale"), self.params.name
        )

    def _weights_gains(self, vector: np.ndarray, Q: np.ndarray, R: float) -> np.ndarray:
        """PID gains of LQR weights on a row's single-link model (NaN: its parameters fail)."""
        try:
            model = SingleLinkModel.from_params(Params.from_vector(vector, self.params.name))
            return lqr_pid(model, Q=Q, R=float(R)).gains.as_array()
        except MarylandError:
            return np.full(3, np.inf)  # the batch reports the row's parameter error


def _rows(
    indices: list[int], names: list[str], inputs: np.ndarray, batch: BatchResult
) -> list[dict[str, object]]:
    """The table rows of one evaluated group."""
    rows = []
    for index, values, metrics, failure in zip(
        indices, inputs.tolist(), batch.metrics, batch.failures, strict=True
    ):
        row: dict[str, object] = {"variant": index, **dict(zip(names, values, strict=True))}
        row["status"] = "ok" if failure is None else "failed"
        row["failure"] = failure or ""
        if metrics is None:
            row.update(dict.fromkeys(METRIC_COLUMNS, math.nan))
        else:
            row.update({f"rms_error_{i + 1}": metrics.rms_error_rad[i] for i in range(3)})
            row["max_error_rad"] = max(metrics.max_error_rad)
            row["max_abs_voltage_V"] = metrics.max_abs_voltage_V
            row["max_abs_tau_Nm"] = metrics.max_abs_tau_Nm
            row["max_constraint_residual_m2"] = metrics.max_constraint_residual_m2
        rows.append(row)
    return rows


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
    group_size: int = DEFAULT_GROUP_SIZE,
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
        json.dumps(
            {"file": spec.text_hash, "table": table.tolist(), "dt": spec.settings.dt}
        ).encode()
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
    batch = simulate_table(
        spec.variant_table(inputs), spec.settings, group_size=len(indices), threads=threads,
        references=spec.references,
    )  # fmt: skip
    return _rows(indices, names, inputs, batch)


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
