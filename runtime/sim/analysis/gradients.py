"""Exact gradients of a whole run's cost, by CasADi's algorithmic differentiation.

The run is the closed-loop step of `...loop.graph` (the one every engine
integrates) with a running sum appended to its state, rolled out as a
``mapaccum`` of `CHUNK_STEPS`-step chunks over the run's N + 1 rows (the same
rows the metrics cover; padding rows weigh 0). Differentiating that graph
gives the gradient of the cost with respect to the PID gains and to every
entry of the parameter vector at once.

Reverse mode: one adjoint sweep gives all 24 derivatives (3 gains, 21
parameters) at a few times the cost of the run itself; forward mode needs a
sweep per direction, and costs more for the 3 gains alone
(``scripts/benchmark_gradient.py`` times the three). The function is
compiled into the cache once per loop structure and run length (a few
seconds), then reused.

Costs (e = theta_ref - theta1 over the three limbs and every row, V the motor
voltages; ``voltage_weight`` in rad/V):

- ``rms``: sqrt(mean e^2) + voltage_weight * sqrt(mean V^2)
- ``max``: max |e| + voltage_weight * max |V| (its gradient is that of the
  row and limb where the maximum is attained)

`run_cost_over_weights` carries the gradient on to the LQR weights that
design the paper's PID.

A real robot's effects: joint friction and the driver's limits are smooth or
piecewise smooth and differentiate as they are. The measurement noise enters
as the run's fixed draws (`..execution.noise`), so the gradient is that of the run with
those draws, exact. An encoder's rounding has derivative 0 almost everywhere,
which would cut the feedback through the measured angle out of the gradient;
the gradient passes straight through it instead (the rounding's offset at each
sample taken from the run itself, `encoder_rounding`, d theta_m / d theta1 = 1):
the derivative of the loop with the encoder's steps held where they fell, blind
to where a count would flip (a finite difference across a flip jumps).
"""

from __future__ import annotations

import dataclasses
import functools
from dataclasses import dataclass
from typing import Any

import casadi as ca
import numpy as np

from ...choices import ControllerMode
from ...errors import DivergenceError, ParameterError
from ...loop.graph import build_step, controller_reading
from ...loop.settings import GAIN_UNITS, PIDGains
from ...loop.structure import OUTPUTS, LoopStructure
from ...model.compiled import compile_cached
from ...model.params import PARAM_NAMES, ZERO_OFFSET_NAMES
from ...model.robot import Robot
from ..design.single_link import SingleLinkModel, lqr_pid, lqr_pid_jacobian
from ..execution.executor import execute
from ..execution.inputs import RunBatch, prepare_run, reference_inputs
from ..setup.settings import PAPER_Q, PAPER_R, RunSettings
from .step_check import check_step

#: Steps per inner chunk of the rolled-out run (the graph compiled once per chunk).
CHUNK_STEPS = 256
#: The costs `run_cost` differentiates.
COSTS = ("rms", "max")


@dataclass(frozen=True)
class RunCost:
    """A run's cost and its exact gradient.

    Attributes
    ----------
    cost : str
        Which cost (`COSTS`).
    value : float
        rad (plus ``voltage_weight`` times V).
    d_gains : dict of str to float
        d cost / d K for K_i, K_p, K_d (cost unit per gain unit, `GAIN_UNITS`), or
        for each entry ``G_i_jk`` ... of a coupled law's matrices.
    d_params : dict of str to float
        d cost / d entry of the parameter vector, by `PARAM_NAMES` (per SI unit).
    """

    cost: str
    value: float
    d_gains: dict[str, float]
    d_params: dict[str, float]


def run_cost(
    robot: Robot, settings: RunSettings, cost: str = "rms", voltage_weight: float = 0.0
) -> RunCost:
    """The cost of the run of ``settings`` on ``robot`` and its gradient (reverse mode).

    Raises
    ------
    ParameterError
        An unknown cost or a negative or non-finite weight.
    StepLimitError
        The step is beyond RK4's stability limit for the run's loop (`.step_check`).
    DivergenceError
        The run's state became non-finite (no gradient exists).
    """
    if cost not in COSTS:
        raise ParameterError(f"cost = {cost!r}; valid: {', '.join(COSTS)}")
    if not (np.isfinite(voltage_weight) and voltage_weight >= 0):
        raise ParameterError(f"voltage_weight = {voltage_weight!r} rad/V must be >= 0")
    check_step(robot, settings)  # (before the run that an encoder's rounding needs)
    structure, chunks, arguments = cost_inputs(robot, settings, voltage_weight)
    value, gradient = cost_gradient(structure, chunks, cost)(*arguments)
    value, gradient = float(value), np.array(gradient).ravel()
    if not np.isfinite(value):
        raise DivergenceError(
            "the run diverged (non-finite state): no gradient; simulate it for the likely cause"
        )
    n_params = len(PARAM_NAMES)
    d_params = dict(zip(PARAM_NAMES, gradient[:n_params].tolist(), strict=True))
    d_constants = dict(zip(structure.constants.names, gradient[n_params:].tolist(), strict=True))
    d_gains = {name: d_constants[name] for name in structure.gains.names}
    return RunCost(cost, value, d_gains, d_params)


def cost_inputs(
    robot: Robot, settings: RunSettings, voltage_weight: float = 0.0
) -> tuple[LoopStructure, int, tuple]:
    """The run's loop structure, its length in chunks and the arguments of `cost_graph`'s
    inputs: (x0, u, params, constants, rows, voltage_weight), u with one column per row:
    the step's inputs (the run's noise draws held fixed), for a discrete controller the
    encoder's rounding at each row (`encoder_rounding`), then the row's weight (1, or 0
    for the padding to whole chunks)."""
    batch = prepare_run(reference_inputs(robot, settings), robot.params, settings)
    rows = batch.steps + 1
    chunks = -(-rows // CHUNK_STEPS)
    reference = batch.inputs(0)
    if batch.structure.mode is ControllerMode.DISCRETE:
        reference = np.hstack([reference, encoder_rounding(batch)])
    u = np.zeros((chunks * CHUNK_STEPS, reference.shape[1] + 1))
    u[:rows, :-1], u[rows:, :-1] = reference, reference[-1]  # the reference held beyond
    u[:rows, -1] = 1.0  # the weight of each row: padding rows do not count
    x0 = np.r_[batch.x0[0], 0.0, 0.0]
    arguments = (x0, u.T, batch.params[0], batch.constants[0], rows, voltage_weight)
    return batch.structure, chunks, arguments


def encoder_rounding(batch: RunBatch) -> np.ndarray:
    """The encoder's offset from the measured angle at each of the run's rows, (N + 1, 3),
    rad: Q(m - z) + z - m with m = theta1 + noise_std n and z the encoders' zeros
    (`...loop.graph.controller_reading`), from the run itself (the whole-run C, one lane),
    zero without an encoder and between samples. What the straight-through step
    (`...loop.graph.build_step`) adds to the angle: the run's value, derivative 1."""
    structure, constants = batch.structure, batch.constants[0]
    counts = float(constants[structure.constants["encoder_counts"]][0])
    rounding = np.zeros((batch.steps + 1, 3))
    if counts == 0:
        return rounding
    output = execute(batch, lanes=1, traces=True)
    if output.failures[0] is not None:
        raise DivergenceError(
            "the run diverged (non-finite state): no gradient; simulate it for the likely cause"
        )
    u = batch.inputs(0)
    noise = float(constants[structure.constants["noise_std"]][0])
    angle = output.traces[0].outputs["theta1"] + noise * u[:, structure.inputs["noise"]]
    ticks = u[:, structure.inputs["tick"]][:, 0] != 0
    zero = batch.params[0][[PARAM_NAMES.index(name) for name in ZERO_OFFSET_NAMES]]
    rounding[ticks] = controller_reading(angle[ticks], counts, zero) - angle[ticks]
    return rounding


@dataclass(frozen=True)
class WeightCost:
    """A run's cost with LQR-tuned gains, and its exact gradient in the LQR weights.

    Attributes
    ----------
    value : float
    gains : PIDGains
        ``lqr_pid`` of the weights on the robot's single-link model.
    d_weights : dict of str to float
        d cost / d Q1, Q2, Q3 and R.
    """

    value: float
    gains: PIDGains
    d_weights: dict[str, float]


def run_cost_over_weights(
    robot: Robot,
    settings: RunSettings,
    Q: Any = PAPER_Q,
    R: float = PAPER_R,
    cost: str = "rms",
    voltage_weight: float = 0.0,
) -> WeightCost:
    """The cost of the run with the paper's LQR-PID design at weights (Q, R), and its gradient.

    The gains are `..design.single_link.lqr_pid` of diag(Q) and R on the robot's
    single-link model (motor constant the settings' K_m); the gradient chains
    the run's (`run_cost`) with the design's exact Jacobian
    (`..design.single_link.lqr_pid_jacobian`, implicit differentiation of the
    Riccati equation).
    """
    model = SingleLinkModel.from_params(robot.params, motor_constant=settings.motor.K_m)
    gains = lqr_pid(model, Q, R).gains
    controller = dataclasses.replace(settings.controller, gains=gains)
    result = run_cost(
        robot, dataclasses.replace(settings, controller=controller), cost, voltage_weight
    )
    d_gains = np.array([result.d_gains[name] for name in GAIN_UNITS])
    d_weights = d_gains @ lqr_pid_jacobian(model, Q, R)
    names = ("Q1", "Q2", "Q3", "R")
    return WeightCost(result.value, gains, dict(zip(names, d_weights.tolist(), strict=True)))


@functools.lru_cache(maxsize=4)
def cost_gradient(structure: LoopStructure, chunks: int, cost: str) -> ca.Function:
    """(x0, u, params, constants, rows, voltage_weight) -> (cost, d cost / d (params, constants)),
    compiled into the cache."""
    inputs, value = cost_graph(structure, chunks, cost)
    gradient = ca.gradient(value, ca.vertcat(inputs[2], inputs[3]))  # reverse mode
    function = ca.Function(f"run_cost_{cost}_{structure.name}_{chunks}", inputs, [value, gradient])
    return compile_cached(function)


def cost_graph(structure: LoopStructure, chunks: int, cost: str) -> tuple[list[ca.MX], ca.MX]:
    """The rolled-out run's cost as an MX expression of its inputs
    [x0, u, params, constants, rows, voltage_weight] (`cost_inputs` gives their values).

    ``u`` has one column per row, the last entry each row's weight; the state
    carries (x, sum or max of e, sum or max of V).
    """
    discrete = structure.mode is ControllerMode.DISCRETE
    step = build_step(structure, straight_through=discrete)
    n_u = step.size1_in(1)

    x = ca.SX.sym("x", step.sparsity_in(0))
    u = ca.SX.sym("u", n_u + (3 if discrete else 0) + 1)
    params, constants = (
        ca.SX.sym("params", step.sparsity_in(2)),
        ca.SX.sym("c", step.sparsity_in(3)),
    )
    accumulated = ca.SX.sym("accumulated", 2)
    rounding = [u[n_u : n_u + 3]] if discrete else []
    x_next, y = step(x, u[:n_u], params, constants, *rounding)
    outputs = OUTPUTS.split(y)
    error, voltage, weight = outputs["error"], outputs["voltage"], u[-1]
    if cost == "rms":
        added = accumulated + weight * ca.vertcat(ca.sumsqr(error), ca.sumsqr(voltage))
    else:
        row = ca.vertcat(ca.mmax(ca.fabs(error)), ca.mmax(ca.fabs(voltage)))
        added = ca.fmax(accumulated, weight * row)
    augmented = ca.Function(
        "cost_step", [ca.vertcat(x, accumulated), u, params, constants],
        [ca.vertcat(x_next, added)],
    )  # fmt: skip
    inner = augmented.mapaccum("cost_steps", CHUNK_STEPS)
    state = ca.MX.sym("state", augmented.sparsity_in(0))
    chunk_u = ca.MX.sym("u", u.numel(), CHUNK_STEPS)
    chunk_params, chunk_constants = (
        ca.MX.sym("p", params.numel()),
        ca.MX.sym("c", constants.numel()),
    )
    last = inner(
        state, chunk_u, ca.repmat(chunk_params, 1, CHUNK_STEPS),
        ca.repmat(chunk_constants, 1, CHUNK_STEPS),
    )[:, -1]  # fmt: skip
    chunk = ca.Function("cost_chunk", [state, chunk_u, chunk_params, chunk_constants], [last])
    run = chunk.mapaccum("cost_run", chunks)
    x0 = ca.MX.sym("x0", augmented.sparsity_in(0))
    run_u = ca.MX.sym("u", u.numel(), chunks * CHUNK_STEPS)
    run_params, run_constants = (
        ca.MX.sym("params", params.numel()),
        ca.MX.sym("c", constants.numel()),
    )
    rows, voltage_weight = ca.MX.sym("rows"), ca.MX.sym("voltage_weight")
    final = run(x0, run_u, ca.repmat(run_params, 1, chunks), ca.repmat(run_constants, 1, chunks))
    error_part, voltage_part = final[-2, -1], final[-1, -1]
    if cost == "rms":
        value = ca.sqrt(error_part / (3 * rows)) + voltage_weight * ca.sqrt(
            voltage_part / (3 * rows)
        )
    else:
        value = error_part + voltage_weight * voltage_part
    return [x0, run_u, run_params, run_constants, rows, voltage_weight], value
