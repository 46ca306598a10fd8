"""Experiment designs over named inputs: grid, random and Latin-hypercube samples.

A building block of parameter sweeps and Monte Carlo studies: it
only produces the table of variants, reproducibly from a seed; running them
is the batch simulator's job.

Each factor names an input (e.g. ``m_p``, ``K_p``) and how it varies:

- ``values = [...]``: a list, for grid designs;
- ``distribution = "uniform"`` with ``low`` and ``high``;
- ``distribution = "normal"`` with ``mean`` and ``std``, optionally truncated
  to ``[low, high]`` (bounds are respected exactly, by inverse-CDF sampling).

Designs:

- ``grid``: the Cartesian product of every factor's ``values``, the last
  factor varying fastest;
- ``random``: ``samples`` independent draws (NumPy ``default_rng(seed)``);
- ``lhs``: ``samples`` Latin-hypercube points (SciPy ``qmc.LatinHypercube``),
  mapped through each factor's inverse CDF, so every factor has exactly one
  sample in each of ``samples`` equal-probability strata.
"""

from __future__ import annotations

import itertools
import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from ..errors import ParameterError

DESIGN_KINDS = ("grid", "random", "lhs")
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
                raise ParameterError(f"samples = {self.samples!r} must be a positive integer")
            missing = [f.name for f in self.factors if f.distribution is None]
            if missing:
                raise ParameterError(f"a {self.kind} design needs a distribution for: {missing}")

    @property
    def names(self) -> list[str]:
        return [f.name for f in self.factors]

    def table(self) -> np.ndarray:
        """The variants, shape (n_variants, n_factors), columns in `names` order."""
        if self.kind == "grid":
            rows = itertools.product(*(f.values for f in self.factors if f.values is not None))
            return np.array(list(rows), dtype=float)
        assert self.samples is not None
        if self.kind == "random":
            u = np.random.default_rng(self.seed).random((self.samples, len(self.factors)))
        else:
            from scipy.stats import qmc  # on use, as above

            u = qmc.LatinHypercube(d=len(self.factors), seed=self.seed).random(self.samples)
        return np.column_stack([f.quantile(u[:, i]) for i, f in enumerate(self.factors)])

    @classmethod
    def from_mapping(cls, data: dict[str, Any]) -> Design:
        """From the parsed TOML of a sweep file: ``[design]`` and ``[[factor]]`` tables."""
        design = data.get("design")
        if not isinstance(design, dict):
            raise ParameterError("[design] table is missing (kind, samples, seed)")
        for key in design:
            if key not in ("kind", "samples", "seed"):
                raise ParameterError(f"unknown key design.{key}; valid: kind, samples, seed")
        factors = data.get("factor")
        if not isinstance(factors, list) or not factors:
            raise ParameterError("no [[factor]] tables")
        seed = design.get("seed", 0)
        if isinstance(seed, bool) or not isinstance(seed, int):
            raise ParameterError(f"design.seed = {seed!r} must be an integer")
        return cls(
            kind=design.get("kind", ""),
            factors=tuple(Factor.from_table(t) for t in factors),
            samples=design.get("samples"),
            seed=seed,
        )
