"""`simulate`: one closed-loop run of a robot along a trajectory, one compiled call.

The run's reference is checked and computed (`.execution.inputs`), then executed
as a group of one by the executor that batches use too (`.execution.executor`):
fixed-step RK4, default h = 1 ms, the robot at rest on the trajectory's first
point. The step check (`.analysis.step_check`) runs beside the compiled call.
"""

from __future__ import annotations

from concurrent import futures

from ..choices import Backend, Engine
from ..errors import DivergenceError
from ..loop.metrics import DIVERGED_STEP, RUN_COLUMNS
from ..model.robot import Robot
from .analysis.step_check import enforce_step, known_verdict, step_verdict
from .execution.background import in_background
from .execution.executor import execute
from .execution.inputs import prepare_run, reference_inputs
from .execution.result import SimulationResult
from .setup.settings import RunSettings, require_type


def simulate(
    robot: Robot, settings: RunSettings, engine: Engine | str | None = None
) -> SimulationResult:
    """Run the closed loop of ``settings`` on ``robot``; the whole run is one compiled call.

    Parameters
    ----------
    robot : Robot
        Plant parameters (masses needed) and backend.
    settings : RunSettings
        Trajectory, controller, motor, step and duration.
    engine : Engine or {"generated", "casadi", "casadi-vm"}, optional
        What runs it; default the generated whole-run C, or CasADi's VM for a
        robot on the ``casadi-vm`` backend.

    Returns
    -------
    SimulationResult
        Per-step traces at t = 0, dt, ..., N dt, the metrics and what ran.

    Raises
    ------
    UnreachableError
        The trajectory leaves the workspace (names the first bad time, the
        point, the limb and the reason).
    ParameterError
        A run too long for memory (with the estimate).
    StepLimitError
        A fixed step beyond RK4's stability limit for the loop (with the limit;
        ``allow_unstable_step`` runs it anyway).
    DivergenceError
        The state became non-finite (names the time).
    """
    require_type("robot", robot, Robot, "a Robot (Robot.preset('maryland'), Robot(params), ...)")
    require_type("settings", settings, RunSettings, "a RunSettings(trajectory, controller, ...)")
    if engine is None:
        engine = Engine.CASADI_VM if robot.backend == Backend.CASADI_VM else Engine.GENERATED
    reference = reference_inputs(robot, settings)  # names an unreachable point first
    batch = prepare_run(reference, robot.params, settings)
    # The step check (a step beyond RK4's limit goes wrong without diverging): a repeated
    # run's verdict is known at once; else the loop is linearised beside the compiled call
    # (it releases the GIL) and a refused step's run is dropped. The robot's functions are
    # the check's alone meanwhile: the run has a batch.
    known, verdict = known_verdict(robot, settings)
    if known:
        enforce_step(settings, verdict)
        output = execute(batch, engine, lanes=1)
    else:
        check = in_background(step_verdict, robot, settings)
        try:
            output = execute(batch, engine, lanes=1)
        finally:
            futures.wait([check])
        enforce_step(settings, check.result())
    if output.failures[0] is not None:
        from .analysis.diagnosis import diagnose_divergence

        diverged = float(output.metrics[0, RUN_COLUMNS.index(DIVERGED_STEP)]) * settings.dt
        rows = output.traces.get(0)
        cause = diagnose_divergence(
            robot, settings, diverged, None if rows is None else rows.states["p"]
        )
        raise DivergenceError(
            f"the simulation diverged at t = {diverged:.4f} s (non-finite state): {cause}"
        )
    return SimulationResult.of(batch, output, 0, settings, robot.params)
