"""`RunSpec`: what a run is, as a user says it, once for every entry point.

The command line (one option group, `..cli.options.add_run_options`), a
sweep's ``[base]`` table and the Python API all describe a run with these
settings, under these names (snake case; on the command line ``--`` and the
name with dashes: ``voltage_limit`` is ``--voltage-limit``):

=================  ===================================================  ============
setting            what                                                 default
=================  ===================================================  ============
preset / params    the robot: a shipped parameter set or a TOML file    maryland
trajectory         a preset name or a trajectory TOML file              paper
trajectory_scale   the trajectory's excursion from its start, scaled    1
controller         pid (single-link LQR design) or lqr-coupled          pid
gains              K_i, K_p, K_d (instead of a design)                  the design's
Q, R, c_d          the LQR design's weights and the single-link damping paper's
design_pose        where lqr-coupled linearises (m)                     the start
mode, rate         continuous, or discrete at a rate (Hz)               continuous
derivative_filter  discrete derivative filter time constant (s)         0
encoder_counts     discrete: the encoder's counts per revolution         none
noise_std          discrete: Gaussian noise on the measured angle (rad)  0
delay_samples      discrete: controller periods until V is applied       0
seed               the noise's seed (whole number)                      0
voltage_limit      V                                                    none
feedforward        none, gravity, computed-torque                       none
K_m, armature      the motor: tau = K_m V, or an armature R L K_t K_b   K_m = 0.99
torque_limit       the ideal motor's driver limit (N m)                 none
current_limit      the armature's driver limit (A)                      none
dt, duration       RK4 step (s, or "auto") and the run's length (s)     1 ms, the
                                                                        trajectory's
initial_offset     the platform's error at t = 0 (m)                    0
=================  ===================================================  ============

`RunSpec.resolve` makes the run: reads the files (once), designs the gains
when they are not given (the paper's LQR on the single-link model, or the
coupled LQR), chooses the step for ``dt = "auto"`` and checks everything
with the same rules a `RunSettings` applies (`.settings`), so a setting is
refused with the same message wherever it was written. A batch varies a
run's numeric settings row by row under the same names
(`.settings.ROW_SETTINGS`).
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from ..choices import ControllerDesign, ControllerMode, Feedforward, parse_choice
from ..errors import ParameterError
from ..model.params import DEFAULT_PRESET, PRESET_NAMES, Params
from ..model.robot import Robot
from .settings import (
    ARMATURE_NAMES,
    AUTO_STEP,
    DEFAULT_DAMPING,
    DEFAULT_DT,
    DEFAULT_FEEDFORWARD,
    DEFAULT_MODE,
    DEFAULT_SEED,
    GAIN_NAMES,
    NO_DELAY,
    NO_DRIVER_LIMIT,
    NO_ENCODER,
    NO_NOISE,
    NO_OFFSET,
    NO_VOLTAGE_LIMIT,
    OFFSET_NAMES,
    PAPER_MOTOR_CONSTANT,
    PAPER_Q,
    PAPER_R,
    SETTINGS,
    Armature,
    Controller,
    Motor,
    PIDGains,
    RunSettings,
    checked_seed,
)
from .trajectory import DEFAULT_TRAJECTORY, TRAJECTORY_PRESETS, Scaled, Trajectory, load_trajectory


def _about(help: str, metavar: Any = None, elements: tuple[str, ...] = ()) -> dict[str, Any]:
    """A `RunSpec` field's metadata: its help text, its command-line metavar and, for a
    vector, the names of its entries (what a sweep varies them by)."""
    return {"help": help, "metavar": metavar, "elements": elements}


@dataclass(frozen=True)
class RunSpec:
    """A run described by its settings (see the module docstring for the table).

    ``None`` means "not given": the run takes the default, and settings that
    only make sense with another one (a rate without the discrete mode, LQR
    weights beside given gains) are refused when given alone.
    """

    preset: str | None = field(default=None, metadata=_about("shipped parameter set"))
    params: Path | Params | None = field(
        default=None, metadata=_about("parameter file (TOML)", "FILE")
    )
    trajectory: str | Path | Trajectory = field(
        default=DEFAULT_TRAJECTORY, metadata=_about("trajectory preset or TOML file", "NAME|FILE")
    )
    trajectory_scale: float = field(
        default=1.0, metadata=_about("scale of the trajectory's excursion from its start", "S")
    )
    controller: ControllerDesign = field(
        default=ControllerDesign.PID,
        metadata=_about(
            "pid: the paper's independent-joint PID, LQR-tuned on the single-link model; "
            "lqr-coupled: one coupled PID, LQR with integral action on the full model "
            "linearised at design_pose (Q, R as for pid)"
        ),
    )
    gains: tuple[float, float, float] | None = field(
        default=None,
        metadata=_about(
            "PID gains instead of the LQR design, V/(rad s), V/rad, V s/rad",
            ("KI", "KP", "KD"),
            GAIN_NAMES,
        ),
    )
    Q: tuple[float, float, float] | None = field(
        default=None,
        metadata=_about(
            "LQR state weights of (int e, e, e_dot)", ("Q1", "Q2", "Q3"), ("Q1", "Q2", "Q3")
        ),
    )
    R: float | None = field(default=None, metadata=_about("LQR input weight"))
    c_d: float | None = field(
        default=None, metadata=_about("the single-link model's viscous damping, N m s/rad")
    )
    design_pose: tuple[float, float, float] | None = field(
        default=None,
        metadata=_about("lqr-coupled: the pose the design linearises at, m", ("X", "Y", "Z")),
    )
    mode: ControllerMode = field(
        default=DEFAULT_MODE,
        metadata=_about("continuous (the paper's) or discrete, sampled at rate with a hold"),
    )
    rate: float | None = field(
        default=None, metadata=_about("the discrete controller's rate, Hz", "HZ")
    )
    derivative_filter: float | None = field(
        default=None,
        metadata=_about(
            "the discrete derivative's filter time constant, s (0: a difference)", "T_F"
        ),
    )
    encoder_counts: int | None = field(
        default=NO_ENCODER,
        metadata=_about("discrete: the controller reads encoders of N counts per revolution", "N"),
    )
    noise_std: float = field(
        default=NO_NOISE,
        metadata=_about("discrete: Gaussian noise on each measured angle, rad", "RAD"),
    )
    delay_samples: int = field(
        default=NO_DELAY,
        metadata=_about(
            "discrete: controller periods from a measurement to its voltage at the motor", "K"
        ),
    )
    seed: int = field(
        default=DEFAULT_SEED,
        metadata=_about("the measurement noise's seed: the same seed, the same noise", "SEED"),
    )
    voltage_limit: float = field(
        default=NO_VOLTAGE_LIMIT, metadata=_about("motor voltage limit, V", "V")
    )
    feedforward: Feedforward = field(
        default=DEFAULT_FEEDFORWARD, metadata=_about("voltage from the generated inverse dynamics")
    )
    K_m: float = field(default=PAPER_MOTOR_CONSTANT, metadata=_about("motor constant, N m/V"))
    armature: tuple[float, float, float, float] | None = field(
        default=None,
        metadata=_about(
            "armature motor model: ohm, H, N m/A, V s/rad (instead of tau = K_m V)",
            ("R", "L", "KT", "KB"),
            ARMATURE_NAMES,
        ),
    )
    torque_limit: float = field(
        default=NO_DRIVER_LIMIT,
        metadata=_about("the ideal motor's driver: torque limit, N m", "N_M"),
    )
    current_limit: float = field(
        default=NO_DRIVER_LIMIT,
        metadata=_about("the armature's driver: current limit, A (with --armature)", "A"),
    )
    dt: float | str = field(
        default=DEFAULT_DT,
        metadata=_about(
            "RK4 step, s, or auto: the largest stable step that meets the accuracy tolerance",
            "S|auto",
        ),
    )
    duration: float | None = field(default=None, metadata=_about("the run's length, s", "S"))
    initial_offset: tuple[float, float, float] = field(
        default=NO_OFFSET,
        metadata=_about("the platform's position error at t = 0, m", ("X", "Y", "Z"), OFFSET_NAMES),
    )
    allow_unstable_step: bool = field(
        default=False,
        metadata=_about("run a fixed step beyond RK4's stability limit anyway (refused otherwise)"),
    )

    def __post_init__(self) -> None:
        set_ = lambda name, value: object.__setattr__(self, name, value)  # noqa: E731
        set_("controller", parse_choice(ControllerDesign, "controller", self.controller))
        set_("mode", parse_choice(ControllerMode, "mode", self.mode))
        set_("feedforward", parse_choice(Feedforward, "feedforward", self.feedforward))
        if self.preset is not None:
            if self.params is not None:
                raise ParameterError("give the robot as preset or as params, not both")
            if self.preset not in PRESET_NAMES:
                raise ParameterError(
                    f"unknown preset {self.preset!r}; valid presets: {', '.join(PRESET_NAMES)}"
                )
        if isinstance(self.params, str):
            set_("params", Path(self.params))
        for name, size in (("gains", 3), ("Q", 3), ("design_pose", 3), ("armature", 4),
                           ("initial_offset", 3)):  # fmt: skip
            value = getattr(self, name)
            if value is not None:
                set_(name, _numbers(name, value, size))
        for name in ("trajectory_scale", "voltage_limit", "K_m", "rate", "derivative_filter",
                     "torque_limit", "current_limit", "duration"):  # fmt: skip
            value = getattr(self, name)
            if value is not None:
                set_(name, SETTINGS[name].check(value))
        for name in ("encoder_counts", "delay_samples"):
            value = getattr(self, name)
            if value is not None:
                set_(name, int(SETTINGS[name].check(value)))
        set_("noise_std", SETTINGS["noise_std"].check(self.noise_std))
        set_("seed", checked_seed(self.seed))
        if self.R is not None:
            set_("R", SETTINGS["R"].check(self.R))
        if self.c_d is not None:
            set_("c_d", SETTINGS["c_d"].check(self.c_d))
        if not isinstance(self.allow_unstable_step, bool):
            raise ParameterError(
                f"allow_unstable_step = {self.allow_unstable_step!r} must be true or false"
            )
        if self.dt != AUTO_STEP:
            if isinstance(self.dt, str):
                raise ParameterError(f"dt = {self.dt!r} must be a step in s or {AUTO_STEP!r}")
            set_("dt", SETTINGS["dt"].check(self.dt))
        self._check_what_goes_together()

    def _check_what_goes_together(self) -> None:
        """Refuse a setting that would do nothing beside the others given."""
        designed = "LQR weights Q, R and the damping c_d tune the gains"
        if self.gains is not None:
            if self.controller is ControllerDesign.LQR_COUPLED:
                raise ParameterError(
                    "gains are the independent-joint PID's; controller = lqr-coupled designs its "
                    "own gain matrices (tune them with Q, R): give one or the other"
                )
            given = [name for name in ("Q", "R", "c_d") if getattr(self, name) is not None]
            if given:
                raise ParameterError(
                    f"gains set the PID gains directly, so {', '.join(given)} ({designed} "
                    "otherwise) would do nothing: give one or the other"
                )
        if self.design_pose is not None and self.controller is not ControllerDesign.LQR_COUPLED:
            raise ParameterError(
                "design_pose is where controller = lqr-coupled linearises the model; the PID is "
                "designed on the single-link model: set controller = lqr-coupled, or leave it out"
            )
        if self.c_d is not None and self.controller is ControllerDesign.LQR_COUPLED:
            raise ParameterError(
                "c_d is the single-link model's damping, which controller = lqr-coupled does not "
                "use (it linearises the full model): leave it out"
            )

    @classmethod
    def from_mapping(
        cls, data: Mapping[str, Any], folder: Path | None = None, where: str = ""
    ) -> RunSpec:
        """From a mapping of setting names (a sweep's ``[base]``, the command line's options);
        files are relative to ``folder``; ``where`` prefixes the names in messages
        (``base.``)."""
        valid = [f.name for f in dataclasses.fields(cls)]
        for key in data:
            if key not in valid:
                raise ParameterError(f"unknown key {where}{key}; valid: {', '.join(valid)}")
        values = dict(data)
        folder = Path(folder or ".")
        if isinstance(values.get("params"), str | Path):
            values["params"] = folder / values["params"]
        trajectory = values.get("trajectory")
        if isinstance(trajectory, str | Path) and str(trajectory) not in TRAJECTORY_PRESETS:
            values["trajectory"] = folder / trajectory
        try:
            return cls(**values)
        except (TypeError, ValueError) as exc:
            if where and isinstance(exc, ParameterError):
                raise ParameterError(f"{where}{exc}") from exc
            raise

    def given(self) -> dict[str, Any]:
        """The settings that differ from their defaults, by name."""
        return {
            f.name: getattr(self, f.name)
            for f in dataclasses.fields(self)
            if getattr(self, f.name) != f.default
        }

    def load_params(self) -> Params:
        """The robot's parameters (reads its file, if any)."""
        if isinstance(self.params, Params):
            return self.params
        if self.params is not None:
            return Params.from_toml(self.params)
        return Params.preset(self.preset or DEFAULT_PRESET)

    def load_trajectory(self) -> Trajectory:
        """The trajectory, scaled by ``trajectory_scale`` (reads its file, if any)."""
        trajectory = self.trajectory
        if not isinstance(trajectory, str | Path):
            base: Trajectory = trajectory
        else:
            base = load_trajectory(str(trajectory))
        return base if self.trajectory_scale == 1.0 else Scaled(base, self.trajectory_scale)

    def resolve(self, params: Params | None = None) -> Run:
        """The run: the robot, its `RunSettings`, how its gains were designed and how its step
        was chosen.

        Parameters
        ----------
        params : Params, optional
            Already loaded parameters (default: `load_params`).

        Raises
        ------
        ParameterError, MissingDynamicsError, UnreachableError, InputError
            A setting, a file or the design, with the same messages as the
            classes that check them.
        """
        params = params or self.load_params()
        robot = Robot(params)
        trajectory = self.load_trajectory()
        motor = Motor(
            self.K_m, Armature(*self.armature) if self.armature else None,
            torque_limit=self.torque_limit, current_limit=self.current_limit,
        )  # fmt: skip
        design: Any = None
        if self.gains is not None:
            gains: Any = PIDGains(*self.gains)
        elif self.controller is ControllerDesign.PID:
            design = self.single_link_tuning(params)
            gains = design.gains
        else:
            from .coupled_lqr import coupled_lqr

            pose = self.design_pose or trajectory.evaluate(np.zeros(1))[0][0]
            design = coupled_lqr(robot, pose, self.Q or PAPER_Q, self._R, motor)
            gains = design.gains
        controller = Controller(
            gains, mode=self.mode, rate=self.rate, derivative_filter=self.derivative_filter,
            voltage_limit=self.voltage_limit, feedforward=self.feedforward,
            encoder_counts=self.encoder_counts, noise_std=self.noise_std,
            delay_samples=self.delay_samples,
        )  # fmt: skip
        automatic = self.dt == AUTO_STEP
        settings = RunSettings(
            trajectory, controller, motor, dt=DEFAULT_DT if automatic else float(self.dt),
            duration=self.duration, initial_offset=self.initial_offset,
            allow_unstable_step=self.allow_unstable_step, seed=self.seed,
        )  # fmt: skip
        choice = None
        if automatic:
            from .step_choice import choose_step

            choice = choose_step(robot, settings)
            settings = choice.settings
        return Run(self, robot, settings, design, choice)

    @property
    def _R(self) -> float:
        return PAPER_R if self.R is None else self.R

    def single_link_model(self, params: Params):
        """The paper's single-link model of ``params`` with this spec's damping and K_m."""
        from .single_link import SingleLinkModel

        damping = DEFAULT_DAMPING if self.c_d is None else self.c_d
        return SingleLinkModel.from_params(params, c_d=damping, motor_constant=self.K_m)

    def single_link_tuning(self, params: Params):
        """The paper's LQR design on `single_link_model` with this spec's Q and R (`LQRTuning`)."""
        from .single_link import lqr_pid  # python-control: on use

        return lqr_pid(self.single_link_model(params), Q=self.Q or PAPER_Q, R=self._R)


@dataclass(frozen=True)
class Run:
    """A resolved run: what `simulate` takes, and how it came about.

    Attributes
    ----------
    spec : RunSpec
    robot : Robot
    settings : RunSettings
    design : LQRTuning or CoupledTuning or None
        The design of the gains (None where they were given).
    step_choice : StepChoice or None
        How ``dt = "auto"`` chose the step.
    """

    spec: RunSpec
    robot: Robot
    settings: RunSettings
    design: Any = None
    step_choice: Any = None

    def linear_response(self, t: np.ndarray, theta_ref: np.ndarray) -> np.ndarray | None:
        """theta11 of the paper's linear single-link loop following ``theta_ref`` (rad,
        (N,)) at ``t`` (s), the comparison of its Figure 8; None for a coupled law."""
        gains = self.settings.controller.gains
        if not isinstance(gains, PIDGains):
            return None
        from .single_link import linear_response

        return linear_response(self.spec.single_link_model(self.robot.params), gains, t, theta_ref)


def _numbers(name: str, value: Any, size: int) -> tuple[float, ...]:
    """``value`` as ``size`` finite numbers, or a `ParameterError` naming it."""
    if isinstance(value, str) or not hasattr(value, "__len__") or len(value) != size:
        raise ParameterError(f"{name} = {value!r} must be {size} numbers")
    numbers = []
    for entry in value:
        if isinstance(entry, bool) or not isinstance(entry, int | float | np.number):
            raise ParameterError(f"{name} = {value!r} must be {size} numbers")
        if not math.isfinite(entry):
            raise ParameterError(f"{name} = {list(value)!r} must be finite")
        numbers.append(float(entry))
    return tuple(numbers)
