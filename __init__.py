"""maryland: SymPy -> CasADi -> C model of the Maryland (Tsai-Stamper) manipulator.

The package is this folder: ``derive/`` (SymPy derivation and code
generation), ``generated/`` (the committed artefacts) and ``runtime/`` (no
SymPy: the model, one run, many runs, interop, outputs, the command line).
The names below are the short public face; everything else lives at its
path (``maryland.runtime.studies.sweep``, ...). Conventions, equations and the
paper's errata: ``derive/CONVENTIONS.md``.

    from maryland import Robot, RunSpec, simulate
    robot = Robot.preset("maryland")
    theta = robot.ik([0.0, 0.0, 0.35])          # (3, 3): limbs x (theta1, theta2, theta3)
    run = RunSpec(voltage_limit=24.0).resolve()  # the paper run, as `maryland simulate` makes it
    result = simulate(run.robot, run.settings)
"""

from .runtime.errors import (
    DivergenceError,
    FitFailedError,
    ForwardKinematicsError,
    IdentificationError,
    IdentificationWarning,
    InfeasibleError,
    InputError,
    MarylandError,
    MissingDynamicsError,
    ModelBuildError,
    ParameterError,
    StepLimitError,
    UnreachableError,
)
from .runtime.loop.metrics import Metrics
from .runtime.loop.settings import Armature, Controller, CoupledGains, Motor, PIDGains, Sampling
from .runtime.model.params import PARAM_NAMES, PRESET_NAMES, Params
from .runtime.model.robot import Robot
from .runtime.sim.analysis.margins import Margins, margins
from .runtime.sim.design.coupled_lqr import coupled_lqr
from .runtime.sim.design.single_link import SingleLinkModel, lqr_pid, paper_gains
from .runtime.sim.execution.result import SimulationResult
from .runtime.sim.python_control import closed_loop_nlsys
from .runtime.sim.run_spec import RunSpec
from .runtime.sim.setup.paths import BlendedPath, line_path
from .runtime.sim.setup.settings import RunSettings
from .runtime.sim.setup.trajectory import load_trajectory, paper_trajectory
from .runtime.sim.simulate import simulate
from .runtime.studies.calibration import Calibration, calibrate
from .runtime.studies.calibration_poses import PoseChoice, choose_poses
from .runtime.studies.identification import Identification, identify
from .runtime.studies.planning import Plan, PlanLimits, plan
from .runtime.studies.run_log import RunLog, read_log
from .runtime.studies.sweep_store import load_sweep
from .runtime.studies.tuning_constraints import TuningConstraints
from .runtime.studies.variants import Outcome, Variant, simulate_batch

__all__ = [
    "PARAM_NAMES",
    "PRESET_NAMES",
    "Armature",
    "BlendedPath",
    "Calibration",
    "Controller",
    "CoupledGains",
    "DivergenceError",
    "FitFailedError",
    "ForwardKinematicsError",
    "Identification",
    "IdentificationError",
    "IdentificationWarning",
    "InfeasibleError",
    "InputError",
    "Margins",
    "MarylandError",
    "Metrics",
    "MissingDynamicsError",
    "ModelBuildError",
    "Motor",
    "Outcome",
    "PIDGains",
    "ParameterError",
    "Params",
    "Plan",
    "PlanLimits",
    "PoseChoice",
    "Robot",
    "RunLog",
    "RunSettings",
    "RunSpec",
    "Sampling",
    "SimulationResult",
    "SingleLinkModel",
    "StepLimitError",
    "TuningConstraints",
    "UnreachableError",
    "Variant",
    "calibrate",
    "choose_poses",
    "closed_loop_nlsys",
    "coupled_lqr",
    "identify",
    "line_path",
    "load_sweep",
    "load_trajectory",
    "lqr_pid",
    "margins",
    "paper_gains",
    "paper_trajectory",
    "plan",
    "read_log",
    "simulate",
    "simulate_batch",
]
