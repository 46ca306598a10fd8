"""Which parameters matter for tracking: exact derivatives of a run's cost, scaled to 1 %.

`parameter_sensitivity` differentiates one run (`..sim.analysis.gradients.run_cost`,
reverse mode) and reports, for each physical parameter and each gain, the
change of the cost a +1 % change of it makes to first order:
d cost / d q * 0.01 q. Parameters that are 0 (the offsets s and f of the
paper's robot) have no 1 % change: their derivative is reported per unit.

A robot with joint friction also gets a row per friction entry and joint
(``viscous_1`` ...): what a 1 % error in an identified friction costs.

Geometry derivatives hold the controller's reference (the IK of the
trajectory) at the nominal parameters: they measure a robot whose geometry
differs from its model's, which is what an error in a length does.
"""

from __future__ import annotations

from dataclasses import dataclass

from ..loop.settings import GAIN_UNITS
from ..model.params import (
    FIELD_UNITS,
    FRICTION_KEYS,
    LENGTH_NAMES,
    MASS_NAMES,
    PARAM_NAMES,
    field_key,
)  # fmt: skip
from ..model.robot import Robot
from ..sim.analysis.gradients import run_cost
from ..sim.setup.settings import RunSettings, require_pid

#: The parameters reported: each limb's lengths and the masses (phi and gravity are left out).
SENSITIVITY_PARAMETERS = (*LENGTH_NAMES, *MASS_NAMES)
#: The relative change each effect is scaled to.
RELATIVE_CHANGE = 0.01


@dataclass(frozen=True)
class Sensitivity:
    """One parameter's (or gain's) derivative of the cost and its 1 % effect.

    Attributes
    ----------
    name, unit : str
    value : float
        The nominal value, in ``unit``.
    derivative : float
        d cost / d value, cost unit (rad) per ``unit``.
    effect : float or None
        derivative * `RELATIVE_CHANGE` * value, rad; None where value is 0.
    """

    name: str
    unit: str
    value: float
    derivative: float
    effect: float | None


def parameter_sensitivity(
    robot: Robot, settings: RunSettings, cost: str = "rms"
) -> tuple[float, list[Sensitivity]]:
    """The cost of the run and every parameter's and gain's sensitivity, largest effect first."""
    result = run_cost(robot, settings, cost)
    gains = require_pid(settings.controller.gains, "the sensitivity study")
    vector = robot.params.vector()
    rows = [
        _row(name, FIELD_UNITS[field_key(name)], vector[PARAM_NAMES.index(name)],
             result.d_params[name])
        for name in SENSITIVITY_PARAMETERS
    ]  # fmt: skip
    if not robot.params.friction.is_zero:
        rows += [
            _row(name, unit, vector[PARAM_NAMES.index(name)], result.d_params[name])
            for key, (unit, _) in FRICTION_KEYS.items()
            for name in (f"{key}_{i}" for i in (1, 2, 3))
        ]
    rows += [
        _row(name, unit, getattr(gains, name), result.d_gains[name])
        for name, unit in GAIN_UNITS.items()
    ]
    rows.sort(key=lambda row: -abs(row.effect) if row.effect is not None else 0.0)
    return result.value, rows


def _row(name: str, unit: str, value: float, derivative: float) -> Sensitivity:
    effect = None if value == 0 else derivative * RELATIVE_CHANGE * value
    return Sensitivity(name, unit, float(value), float(derivative), effect)
