"""The robots a design must work on (``tune --uncertainty FILE``): a worst case over variants.

A real robot's masses, friction, motor constant and delay are known to a tolerance. An
uncertainty file states them as a sweep file's ``[design]`` and ``[[factor]]`` tables
(`.designs.Design`: a grid, random or Latin-hypercube design of the factors), without a
``[base]``: the run is the tuner's own. The tuner then scores each candidate by its worst
variant (the largest worst-limb RMS error; a candidate any variant of which fails fails),
checks its limits on every variant (the least margin, the largest chatter), and each
variant draws its own noise (`..sim.execution.noise.variant_seeds` of the run's seed).

The factors are the robot's and the run's: any sweep factor but the gains and the
weights of their design, which are what the tuner chooses.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..errors import ParameterError
from ..fileio import read_toml
from ..loop.settings import GAIN_NAMES, PIDGains
from ..model.robot import Robot
from ..sim.run_spec import RunSpec
from ..sim.setup.settings import ROW_SETTINGS, RunSettings, check_varied, require_pid
from .designs import Design
from .sweep import DESIGN_FACTORS, FACTOR_NAMES, SweepSpec
from .variants import VariantTable

#: The most variants an uncertainty design may have: each candidate runs every one, and
#: a candidate's limits are checked on each.
MAX_UNCERTAINTY_VARIANTS = 1000
#: The factors a tuner chooses, so an uncertainty may not vary them.
TUNED_FACTORS = (*GAIN_NAMES, *DESIGN_FACTORS)


@dataclass(frozen=True)
class Uncertainty:
    """The variants of an uncertainty design.

    Attributes
    ----------
    table : VariantTable
        One row per variant (its parameters, settings and noise seed); the gains are
        each candidate's (`with_gains`).
    design : Design
    source : str
        Where it came from (the file), for messages.
    """

    table: VariantTable
    design: Design
    source: str

    @classmethod
    def from_toml(
        cls,
        path: str | Path,
        robot: Robot,
        settings: RunSettings,
        max_variants: int = MAX_UNCERTAINTY_VARIANTS,
    ) -> Uncertainty:
        """Parse and check the uncertainty file ``path`` about ``robot`` and ``settings``.

        Raises
        ------
        ParameterError
            One line naming the file: not TOML, a table other than design and factor, a
            factor that is not sweepable or that the tuner chooses, a setting the run has
            no such thing as, more than ``max_variants`` variants.
        """
        path = Path(path)
        data = read_toml(path, "uncertainty")
        try:
            return cls.from_mapping(data, robot, settings, str(path), max_variants)
        except ParameterError as exc:
            raise ParameterError(f"{path}: {exc}") from exc

    @classmethod
    def from_mapping(
        cls,
        data: dict[str, object],
        robot: Robot,
        settings: RunSettings,
        source: str = "uncertainty",
        max_variants: int = MAX_UNCERTAINTY_VARIANTS,
    ) -> Uncertainty:
        """From the tables as read (`from_toml`'s checks, its errors without the file)."""
        for key in data:
            if key not in ("design", "factor"):
                raise ParameterError(
                    f"unknown table {key}; an uncertainty has design and factor tables (the "
                    "run is the tuner's own options)"
                )
        design = Design.from_mapping(data, max_variants)
        for factor in design.factors:
            if factor.name in TUNED_FACTORS:
                raise ParameterError(
                    f"factor {factor.name!r} is what the tuner chooses; an uncertainty varies "
                    "the robot and the run (masses, friction, K_m, delay_samples, ...)"
                )
            if factor.name not in FACTOR_NAMES:
                valid = [name for name in FACTOR_NAMES if name not in TUNED_FACTORS]
                raise ParameterError(
                    f"factor {factor.name!r} is not one a design varies; valid: {', '.join(valid)}"
                )
        check_varied([name for name in design.names if name in ROW_SETTINGS], settings)
        gains = require_pid(settings.controller.gains, "an uncertainty design")
        base = RunSpec(gains=tuple(gains.as_array().tolist()))  # the rows' gains: no design
        spec = SweepSpec(base, robot.params, settings, design)
        rows = design.table()
        return cls(spec.variant_table(rows, np.arange(len(rows))), design, source)

    def __len__(self) -> int:
        return len(self.table)

    def with_gains(self, gains: Sequence[PIDGains]) -> VariantTable:
        """Every variant with each of ``gains``: candidate c's variant v is row c *
        len(self) + v."""
        count, table = len(gains), self.table
        columns = {name: np.tile(column, count) for name, column in table.settings.items()}
        values = np.array([g.as_array() for g in gains]).reshape(count, 3)
        for k, name in enumerate(GAIN_NAMES):
            columns[name] = np.repeat(values[:, k], len(self))
        return VariantTable(
            np.tile(table.params, (count, 1)),
            columns,
            None if table.failures is None else tuple(table.failures) * count,
            table.name,
            seeds=None if table.seeds is None else np.tile(table.seeds, count),
        )

    def cases(self, settings: RunSettings) -> list[tuple[Robot, RunSettings]]:
        """Each variant's robot and run (``settings``' gains), for a check of its own."""
        return [
            (Robot(self.table.params_of(v)), self.table.settings_of(v, settings))
            for v in range(len(self))
        ]

    def describe(self, variant: int) -> str:
        """``variant 3 (m_p = 0.45, K_m = 1.1)``: the variant's factor values."""
        row = self.design.rows(variant, variant + 1)[0]
        values = ", ".join(f"{n} = {v:.4g}" for n, v in zip(self.design.names, row, strict=True))
        return f"variant {variant} ({values})"
