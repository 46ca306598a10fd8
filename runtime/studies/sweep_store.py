"""A sweep's results on disk: an append-only Parquet dataset, one part per write.

A sweep folder holds::

    sweep.json                      the design's identity: hash, size, factor names
    parts/part-<first>-<last>.parquet
                                    finished variants (first and last variant number)
    sweep.csv                       small sweeps: the whole table, sorted, written
                                    at the end from the parts

Each part is written to a temporary name and renamed into place (atomic), so a
part either holds its whole group or is not there; its schema carries the
design's hash. Writing costs what the rows written cost, never the rows
written before. Which variants are done comes from the parts' ``variant``
column alone. A part that cannot be read is set aside (renamed ``.corrupt``,
with a warning): its variants count as not done and the next run redoes them.
Nobody but the sweep's client writes here, so a task retried on a cluster
cannot add a row twice.

Columns (one row per variant): ``variant`` (int64), the design's factors
(float64), ``status`` ("ok" or "failed"), ``failure`` (the reason, or empty)
and every metric's columns (`..loop.metrics.METRIC_COLUMNS`, units in
the names or `..loop.metrics.COLUMN_UNITS`; float64, NaN where the run failed).
"""

from __future__ import annotations

import json
import math
import os
import time
import warnings
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq

from ..errors import ParameterError
from ..fileio import RUN_RECORD, SWEEP_RECORD, atomic_output, atomic_write_bytes, json_bytes
from ..loop.metrics import METRIC_COLUMNS

PARTS = "parts"
CSV = "sweep.csv"
#: A part is written once this many rows wait, or this many seconds after the last.
PART_ROWS = 8192
PART_SECONDS = 10.0
#: sweep.csv is written for sweeps up to this many variants (unless told otherwise).
CSV_ROWS = 100_000
_HASH_KEY = b"maryland.design_hash"


class SweepRecordWarning(RuntimeWarning):
    """A part of a sweep could not be read: it was set aside and is redone."""


#: The column of each variant's measurement-noise seed (`..sim.execution.noise.variant_seeds`).
SEED_COLUMN = "seed"


def schema(names: Sequence[str], design_hash: str) -> pa.Schema:
    """The columns of a sweep over factors ``names``, with the design's hash."""
    fields = [pa.field("variant", pa.int64())]
    fields += [pa.field(name, pa.float64()) for name in names]
    fields += [pa.field("status", pa.string()), pa.field("failure", pa.string())]
    fields.append(pa.field(SEED_COLUMN, pa.int64()))
    fields += [pa.field(name, pa.float64()) for name in METRIC_COLUMNS]
    return pa.schema(fields, metadata={_HASH_KEY: design_hash.encode()})


class SweepStore:
    """The results folder of one design: what is done, and where new rows go.

    Parameters
    ----------
    folder : Path
    design_hash : str
        The design's identity; a folder holding another is refused.
    size : int
        Variants in the design.
    names : sequence of str
        The design's factors.
    """

    def __init__(self, folder: Path, design_hash: str, size: int, names: Sequence[str]) -> None:
        self.folder, self.parts = Path(folder), Path(folder) / PARTS
        self.design_hash, self.size, self.names = design_hash, size, list(names)
        self.schema = schema(self.names, design_hash)
        self._waiting: list[pa.Table] = []
        self._waiting_rows = 0
        self._last_write = time.monotonic()
        #: Seconds each part took to write, in order (for the benchmark).
        self.write_times: list[float] = []
        self._claim()

    def _claim(self) -> None:
        """Write sweep.json for this design, or check that the folder holds it. A folder
        whose record is another design's but that holds no finished part (a sweep that
        failed at its start) has nothing to lose: this design takes it over."""
        record = self.folder / SWEEP_RECORD
        identity = {"design_hash": self.design_hash, "variants": self.size, "factors": self.names}
        if (self.folder / RUN_RECORD).exists():
            raise ParameterError(
                f"{self.folder} holds a simulate run ({RUN_RECORD}): use another --out folder"
            )
        if record.exists():
            try:
                saved = json.loads(record.read_text())
            except (ValueError, OSError) as exc:
                raise ParameterError(
                    f"{record} is not a sweep record ({exc}): delete the folder or use another"
                ) from exc
            if saved.get("design_hash") != self.design_hash and self.part_files():
                held = str(saved.get("design_hash", "?"))[:12]
                raise ParameterError(
                    f"{self.folder} holds results of a different sweep (design hash {held}...): "
                    "use another --out folder or delete it"
                )
        elif (self.folder / CSV).exists() and not self.parts.exists():
            raise ParameterError(
                f"{self.folder} holds a sweep.csv of another sweep and no {SWEEP_RECORD}: "
                "use another --out folder or delete it"
            )
        self.parts.mkdir(parents=True, exist_ok=True)
        atomic_write_bytes(record, json_bytes(identity))
        for leftover in self.parts.glob(".part-*"):  # an interrupted write's temporary file
            leftover.unlink(missing_ok=True)

    def part_files(self) -> list[Path]:
        """The committed parts, in name order."""
        return sorted(self.parts.glob("part-*.parquet"))

    def finished(self) -> np.ndarray:
        """Which variants are done, a bit each (reads only ``variant``).

        Returns
        -------
        ndarray of uint8, shape (ceil(size / 8),)
            Variant k's bit is ``done[k // 8] >> (k % 8) & 1`` (`numpy.packbits`'
            little bit order): an eighth of a byte a variant.
        """
        done = np.zeros(-(-self.size // 8), dtype=np.uint8)
        for part in self.part_files():
            try:
                if pq.read_schema(part).metadata.get(_HASH_KEY) != self.design_hash.encode():
                    raise ValueError("its design hash is another sweep's")
                variants = pq.read_table(part, columns=["variant"]).column(0).to_numpy()
            except (OSError, ValueError, pa.ArrowException) as exc:
                aside = part.with_suffix(".corrupt")
                os.replace(part, aside)
                warnings.warn(
                    f"maryland: {part} cannot be read ({exc}); set aside as {aside.name}, "
                    "its variants are run again",
                    SweepRecordWarning,
                    stacklevel=2,
                )
                continue
            variants = variants[(variants >= 0) & (variants < self.size)]
            np.bitwise_or.at(done, variants >> 3, np.left_shift(1, variants & 7).astype(np.uint8))
        return done

    def append(self, rows: pa.Table) -> None:
        """Queue finished rows; they are written (one part) when enough wait or time passed."""
        self._waiting.append(rows.cast(self.schema))
        self._waiting_rows += rows.num_rows
        waited = time.monotonic() - self._last_write
        if self._waiting_rows >= PART_ROWS or waited >= PART_SECONDS:
            self.flush()

    def flush(self) -> None:
        """Write the waiting rows as one part, atomically (nothing when none wait)."""
        if not self._waiting:
            return
        rows = pa.concat_tables(self._waiting).sort_by("variant")
        variants = rows.column("variant")
        first, last = variants[0].as_py(), variants[-1].as_py()
        start = time.perf_counter()
        path = self.parts / f"part-{first:010d}-{last:010d}.parquet"
        with atomic_output(path) as temporary:
            pq.write_table(rows, temporary)
        self.write_times.append(time.perf_counter() - start)
        self._waiting, self._waiting_rows = [], 0
        self._last_write = time.monotonic()

    def table(self) -> pa.Table:
        """Every finished row, sorted by variant."""
        return load_sweep(self.folder)

    def write_csv(self) -> Path:
        """``sweep.csv`` from the parts, sorted by variant, atomically."""
        import pyarrow.csv as pacsv

        path = self.folder / CSV
        with atomic_output(path) as temporary:
            pacsv.write_csv(self.table(), temporary)
        return path


@dataclass(frozen=True)
class SweepOverview:
    """What a sweep's folder holds, read a few columns at a time (any size fits).

    Attributes
    ----------
    rows, failed : int
        Finished variants, and of those the failed ones.
    sample : pyarrow.Table
        The runs that finished ``ok`` whose variant number is a multiple of the
        smallest power of two that keeps them to ``points`` or so: ``variant``,
        the factors, ``status`` and the metric columns.
    """

    rows: int
    failed: int
    sample: pa.Table


def sweep_overview(folder: str | Path, points: int) -> SweepOverview:
    """`SweepOverview` of the sweep in ``folder``, an even sample of about ``points`` runs."""
    import pyarrow.compute as pc  # on use, as the dataset module: slow to import
    import pyarrow.dataset as ds

    parts = sorted((Path(folder) / PARTS).glob("part-*.parquet"))
    if not parts:
        return SweepOverview(0, 0, load_sweep(folder))
    dataset = ds.dataset([str(p) for p in parts], format="parquet")
    rows = dataset.count_rows()
    failed = dataset.count_rows(filter=ds.field("status") != "ok")
    spacing = 1 << max(0, math.ceil(math.log2(max(rows, 1) / points)))
    keep = (ds.field("status") == "ok") & (pc.bit_wise_and(ds.field("variant"), spacing - 1) == 0)
    columns = [name for name in dataset.schema.names if name != "failure"]
    sample = dataset.to_table(columns=columns, filter=keep).sort_by("variant")
    return SweepOverview(rows, failed, sample)


def load_sweep(folder: str | Path, as_pandas: bool = False):
    """The finished rows of the sweep in ``folder``, sorted by variant.

    Parameters
    ----------
    as_pandas : bool
        A pandas DataFrame instead of a pyarrow Table (needs pandas).

    Raises
    ------
    ParameterError
        ``folder`` holds no sweep, or a part that cannot be read.
    """
    folder = Path(folder)
    parts = sorted((folder / PARTS).glob("part-*.parquet"))
    if not (folder / SWEEP_RECORD).exists():
        raise ParameterError(f"{folder} holds no sweep ({SWEEP_RECORD} is missing)")
    if not parts:
        names = json.loads((folder / SWEEP_RECORD).read_text()).get("factors", [])
        table = schema(names, "").empty_table()
    else:
        table = pa.concat_tables(_read_part(part) for part in parts).sort_by("variant")
    if as_pandas:
        try:
            import pandas  # noqa: F401  (pyarrow's own message when it is missing is obscure)
        except ImportError as exc:
            raise ParameterError("as_pandas needs pandas: pip install pandas") from exc
        return table.to_pandas()
    return table


def _read_part(path: Path) -> pa.Table:
    try:
        return pq.read_table(path)
    except (pa.ArrowException, OSError) as exc:
        raise ParameterError(
            f"{path} cannot be read ({exc}): run the sweep again to set it aside and "
            "redo its variants"
        ) from exc
