"""Experiment designs over named inputs: grid, random and Latin-hypercube samples.

A building block of parameter sweeps and Monte Carlo studies: it
only produces the table of variants, reproducibly from a seed; running them
is the batch simulator's job.

Each factor names an input (e.g. ``m_p``, ``K_p``) and how it varies:

- ``values = [...]``: a list, for grid designs;
- ``distribution = "uniform"`` with ``low`` and ``high``;
- ``distribution = "normal"`` with ``mean`` and ``std``, optionally truncated
  to ``[low, high]`` (bounds are respected exactly, by inverse-CDF sampling).

Designs, each generated lazily (`Design.rows`): any stretch of rows from its
index alone, so a million-row design is never held whole (a Latin hypercube
keeps one permutation of its strata per factor, 8 bytes a row), and the same
rows come out whatever the stretches asked for. A design of more than
`MAX_VARIANTS` is refused unless allowed (`Design.check_size`), naming its
size; a Latin hypercube whose permutations would not fit in half the
machine's memory is refused whatever the limit (a random design streams):

- ``grid``: the Cartesian product of every factor's ``values``, the last
  factor varying fastest (row k in mixed radix);
- ``random``: ``samples`` independent draws, uniform probabilities from
  NumPy's Philox generator keyed by (seed, block of `BLOCK` rows);
- ``lhs``: ``samples`` Latin-hypercube points: for each factor a random
  permutation of the strata (seeded) and a uniform position within the
  stratum (Philox, as above), mapped through each factor's inverse CDF, so
  every factor has exactly one sample in each of ``samples``
  equal-probability strata. (SciPy's ``qmc.LatinHypercube`` draws the same
  kind of design but only all at once.)
"""

from __future__ import annotations

import functools
import math
import os
from dataclasses import dataclass
from typing import Any

import numpy as np

from ..errors import ParameterError

DESIGN_KINDS = ("grid", "random", "lhs")
#: The most variants a design may have unless told otherwise (``--max-variants``): a
#: bigger one is more often a typo than meant, and takes hours or days to run.
MAX_VARIANTS = 10_000_000
#: Seeds are 64-bit keys of the random streams.
SEED_LIMIT = 2**64
#: Bytes per variant and factor of a Latin hypercube's permutations of its strata.
_LHS_BYTES = 8
#: Rows per block of the random streams: row k's numbers depend on (seed, k) only.
BLOCK = 4096
DISTRIBUTIONS = ("uniform", "normal")


def _finite(where: str, key: str, value: Any) -> float:
    if isinstance(value, bool) or not isinstance(value, int | float) or not math.isfinite(value):
        raise ParameterError(f"{where}.{key} = {value!r} must be a finite number")
    return float(value)


@dataclass(frozen=True)
class Factor:
    """One varied input and its values or distribution.

    Parameters
    ----------
    name : str
    values : tuple of float, optional
        For grid designs.
    distribution : {"uniform", "normal"}, optional
        For random and Latin-hypercube designs.
    low, high : float, optional
        Bounds: required for ``uniform``, optional truncation for ``normal``.
    mean, std : float, optional
        For ``normal`` (std > 0).
    """

    name: str
    values: tuple[float, ...] | None = None
    distribution: str | None = None
    low: float | None = None
    high: float | None = None
    mean: float | None = None
    std: float | None = None

    def __post_init__(self) -> None:
        where = f"factor {self.name!r}"
        if (self.values is None) == (self.distribution is None):
            raise ParameterError(f"{where} needs either values = [...] or a distribution")
        if self.values is not None:
            if not self.values:
                raise ParameterError(f"{where}.values is empty")
            for value in self.values:
                _finite(where, "values[]", value)
            return
        if self.distribution not in DISTRIBUTIONS:
            raise ParameterError(
                f"{where}.distribution = {self.distribution!r}; valid: {', '.join(DISTRIBUTIONS)}"
            )
        if self.distribution == "uniform" and (self.low is None or self.high is None):
            raise ParameterError(f"{where}: a uniform distribution needs low and high")
        if self.distribution == "normal" and (self.mean is None or self.std is None):
            raise ParameterError(f"{where}: a normal distribution needs mean and std")
        if self.std is not None and not self.std > 0:
            raise ParameterError(f"{where}.std = {self.std!r} must be positive")
        if self.low is not None and self.high is not None and not self.low < self.high:
            raise ParameterError(f"{where}: low = {self.low!r} must be below high = {self.high!r}")

    def quantile(self, u: np.ndarray) -> np.ndarray:
        """Values at probabilities ``u`` in [0, 1) (the inverse CDF)."""
        if self.distribution == "uniform":
            assert self.low is not None and self.high is not None
            return self.low + (self.high - self.low) * u
        assert self.mean is not None and self.std is not None
        low = -np.inf if self.low is None else (self.low - self.mean) / self.std
        high = np.inf if self.high is None else (self.high - self.mean) / self.std
        from scipy import stats  # on use: SciPy's stats takes most of a second to import

        return stats.truncnorm.ppf(u, low, high, loc=self.mean, scale=self.std)

    @classmethod
    def from_table(cls, table: dict[str, Any]) -> Factor:
        """From a TOML ``[[factor]]`` table (keys as the parameters)."""
        name = table.get("name")
        if not isinstance(name, str) or not name:
            raise ParameterError(f"a factor needs a name, got {table!r}")
        where = f"factor {name!r}"
        valid = ("name", "values", "distribution", "low", "high", "mean", "std")
        for key in table:
            if key not in valid:
                raise ParameterError(f"unknown key {where}.{key}; valid: {', '.join(valid)}")
        numbers = {
            key: _finite(where, key, table[key])
            for key in ("low", "high", "mean", "std")
            if key in table
        }
        values = table.get("values")
        if values is not None:
            if not isinstance(values, list):
                raise ParameterError(f"{where}.values = {values!r} must be a list of numbers")
            values = tuple(_finite(where, "values[]", v) for v in values)
        return cls(name=name, values=values, distribution=table.get("distribution"), **numbers)


@dataclass(frozen=True)
class Design:
    """A design over factors: kind, sample count and seed.

    Parameters
    ----------
    kind : {"grid", "random", "lhs"}
    factors : tuple of Factor
    samples : int, optional
        Number of variants for ``random`` and ``lhs``.
    seed : int
        Seed of every random choice; the same seed gives the same table.
    """

    kind: str
    factors: tuple[Factor, ...]
    samples: int | None = None
    seed: int = 0

    def __post_init__(self) -> None:
        seed = self.seed
        if isinstance(seed, bool) or not isinstance(seed, int) or not 0 <= seed < SEED_LIMIT:
            raise ParameterError(f"design.seed = {seed!r} must be a whole number in [0, 2**64)")
        if self.kind not in DESIGN_KINDS:
            raise ParameterError(f"design kind = {self.kind!r}; valid: {', '.join(DESIGN_KINDS)}")
        if not self.factors:
            raise ParameterError("a design needs at least one factor")
        names = [f.name for f in self.factors]
        if len(set(names)) != len(names):
            raise ParameterError(f"factor names repeat: {names}")
        if self.kind == "grid":
            missing = [f.name for f in self.factors if f.values is None]
            if missing:
                raise ParameterError(
                    f"a grid design needs values for every factor; missing: {missing}"
                )
        else:
            if not (isinstance(self.samples, int) and self.samples > 0):
                written = self.samples
                hint = (
                    f" (written without a point or exponent: {int(written)})"
                    if isinstance(written, float) and written.is_integer() and written > 0
                    else ""
                )
                raise ParameterError(f"samples = {written!r} must be a positive integer{hint}")
            missing = [f.name for f in self.factors if f.distribution is None]
            if missing:
                raise ParameterError(f"a {self.kind} design needs a distribution for: {missing}")

    def check_size(self, max_variants: int = MAX_VARIANTS) -> None:
        """Refuse a design of more than ``max_variants`` variants, or a Latin hypercube
        whose permutations would not fit in memory, before anything is allocated.

        Raises
        ------
        ParameterError
            With the size, the limit and how to go on.
        """
        if isinstance(max_variants, bool) or not (
            isinstance(max_variants, int) and max_variants > 0
        ):
            raise ParameterError(f"max_variants = {max_variants!r} must be a positive whole number")
        size = self.size
        if size > max_variants:
            if self.kind == "grid":
                counts = " x ".join(f"{len(f.values or ())} {f.name}" for f in self.factors)
                what = f"a grid of {counts}"
            else:
                what = f"samples = {self.samples:,}"
            raise ParameterError(
                f"the design has {size:,} variants ({what}), more than max_variants = "
                f"{max_variants:,}: if that is meant, allow it with --max-variants {size} "
                "(Python: max_variants=); its rows stream, a sweep's memory grows by a bit a "
                "variant"
            )
        if self.kind == "lhs":
            needed = _LHS_BYTES * size * len(self.factors)
            memory = os.sysconf("SC_PAGE_SIZE") * os.sysconf("SC_PHYS_PAGES")
            if needed > memory / 2:
                raise ParameterError(
                    f"a Latin hypercube of {size:,} samples keeps a permutation of its strata "
                    f"per factor: {needed / 2**30:.3g} GiB for {len(self.factors)} factors, more "
                    f'than half this machine\'s {memory / 2**30:.3g} GiB; use kind = "random" '
                    "(its rows stream) or fewer samples"
                )

    @property
    def names(self) -> list[str]:
        return [f.name for f in self.factors]

    @property
    def size(self) -> int:
        """Number of variants."""
        if self.kind == "grid":
            return math.prod(len(f.values or ()) for f in self.factors)
        assert self.samples is not None
        return self.samples

    def rows(self, start: int, stop: int) -> np.ndarray:
        """Variants ``start`` to ``stop`` - 1, shape (stop - start, n_factors), `names` order."""
        start, stop = max(0, start), min(stop, self.size)
        index = np.arange(start, max(start, stop))
        if self.kind == "grid":
            columns, rest = [], index
            for factor in reversed(self.factors):  # the last factor varies fastest
                values = np.asarray(factor.values, dtype=float)
                columns.append(values[rest % len(values)])
                rest = rest // len(values)
            return np.column_stack(columns[::-1]) if index.size else np.empty((0, len(columns)))
        u = self._uniform(start, stop)
        if self.kind == "lhs":
            strata = np.column_stack([perm[index] for perm in self._permutations])
            u = (strata + u) / self.size
        return np.column_stack([f.quantile(u[:, i]) for i, f in enumerate(self.factors)])

    def table(self) -> np.ndarray:
        """Every variant, shape (size, n_factors): for small designs (`rows` streams)."""
        return self.rows(0, self.size)

    def extremes(self, chunk: int = 65536) -> np.ndarray:
        """The rows where some factor takes its least or its greatest value, read a
        chunk at a time; shape (k, n_factors), k <= 2 n_factors, in row order."""
        width = len(self.factors)
        best = {side: (np.full(width, np.nan), np.zeros((width, width))) for side in ("lo", "hi")}
        for start in range(0, self.size, chunk):
            rows = self.rows(start, start + chunk)
            for side, pick in (("lo", np.argmin), ("hi", np.argmax)):
                value, row = best[side]
                k = pick(rows, axis=0)
                candidate = rows[k, np.arange(width)]
                better = np.isnan(value) | (
                    candidate < value if side == "lo" else candidate > value
                )
                value[better], row[better] = candidate[better], rows[k[better]]
        unique = {tuple(r) for side in best.values() for r in side[1]}
        return np.array(sorted(unique)) if unique else np.empty((0, width))

    def _uniform(self, start: int, stop: int) -> np.ndarray:
        """Uniform numbers in [0, 1) for rows ``start`` .. ``stop`` - 1, (n, n_factors)."""
        width = len(self.factors)
        blocks = []
        for block in range(start // BLOCK, -(-stop // BLOCK)):
            stream = np.random.Generator(np.random.Philox(key=[self.seed, block]))
            values = stream.random((BLOCK, width))
            low, high = max(start - block * BLOCK, 0), min(stop - block * BLOCK, BLOCK)
            blocks.append(values[low:high])
        return np.concatenate(blocks) if blocks else np.empty((0, width))

    @functools.cached_property
    def _permutations(self) -> list[np.ndarray]:
        """Per factor the stratum of every row (a seeded permutation of 0 .. size - 1)."""
        self.check_size(max_variants=self.size)  # whatever size was allowed, it must fit
        generator = np.random.Generator(np.random.Philox(key=[self.seed, 2**62]))
        return [generator.permutation(self.size) for _ in self.factors]

    @classmethod
    def from_mapping(cls, data: dict[str, Any], max_variants: int = MAX_VARIANTS) -> Design:
        """From the parsed TOML of a sweep file: ``[design]`` and ``[[factor]]`` tables, its
        size checked (`check_size`)."""
        design = data.get("design")
        if not isinstance(design, dict):
            raise ParameterError("[design] table is missing (kind, samples, seed)")
        for key in design:
            if key not in ("kind", "samples", "seed"):
                raise ParameterError(f"unknown key design.{key}; valid: kind, samples, seed")
        factors = data.get("factor")
        if not isinstance(factors, list) or not factors:
            raise ParameterError("no [[factor]] tables")
        result = cls(
            kind=design.get("kind", ""),
            factors=tuple(Factor.from_table(t) for t in factors),
            samples=design.get("samples"),
            seed=design.get("seed", 0),
        )
        result.check_size(max_variants)
        return result
