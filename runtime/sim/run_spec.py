"""`RunSpec`: what a run is, as a user says it, once for every entry point.

The command line (one option group, `..cli.options.add_run_options`), a
sweep's ``[base]`` table and the Python API all describe a run with these
settings, under these names (snake case; on the command line ``--`` and the
name with dashes: ``voltage_limit`` is ``--voltage-limit``).

Each setting is declared once, beside the object a run holds it in: the
controller's, the sampling's and the motor's in `..loop.settings`, the run's own
in `.setup.settings.RunSettings`, the rest (the robot, the trajectory, the gains'
design, the mode) as `RunSpec`'s own fields below. Its name, unit, default, rule
and help come from there, so ``maryland simulate --help`` is the list of them all,
with their defaults.

`RunSpec.resolve` makes the run: reads the files (once), designs the gains
when they are not given (the paper's LQR on the single-link model, or the
coupled LQR), chooses the step for ``dt = "auto"`` and checks everything
with the same rules a `RunSettings` applies (`.setup.settings`), so a setting is
refused with the same message wherever it was written. A batch varies a
run's numeric settings row by row under the same names
(`.setup.settings.ROW_SETTINGS`).
"""

from __future__ import annotations

import dataclasses
import inspect
import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from enum import StrEnum
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from ..choices import ControllerDesign, ControllerMode, parse_choice
from ..errors import ParameterError
from ..loop.settings import (
    ARMATURE_NAMES,
    GAIN_NAMES,
    Armature,
    Controller,
    Motor,
    PIDGains,
    Sampling,
    Setting,
    declared,
    options,
    shown,
)
from ..model.params import DEFAULT_PRESET, PRESET_NAMES, Params
from ..model.robot import Robot
from .design.single_link import LQRTuning, SingleLinkModel, linear_response, lqr_pid
from .setup.settings import (
    AUTO_STEP,
    DEFAULT_DAMPING,
    DEFAULT_DT,
    LQR_WEIGHTS,
    PAPER_Q,
    PAPER_R,
    TRAJECTORY_SCALE,
    RunSettings,
    checked_seed,
)
from .setup.trajectory import (
    DEFAULT_TRAJECTORY,
    TRAJECTORY_PRESETS,
    Scaled,
    Trajectory,
    load_trajectory,
)


@dataclass(frozen=True)
class About:
    """What the command line and the checks know of a `RunSpec` field.

    Attributes
    ----------
    help : str
    metavar : str or tuple of str or None
        A tuple: a vector's entries, as the option's help names them (``--Q Q1 Q2 Q3``).
    elements : tuple of str
        A vector's entries' setting names (what a sweep varies them by).
    words : str or None
        How the default reads in the help where its value does not say it.
    settings : tuple of Setting
        The declared settings it holds (their rules check it); none for the others.
    holder : type or None
        The object a resolved run holds it in (`..loop.settings.Sampling`, ...).
    discrete_because : str
        A sampling setting's reason to be refused beside a continuous controller.
    """

    help: str
    metavar: str | tuple[str, ...] | None = None
    elements: tuple[str, ...] = ()
    words: str | None = None
    settings: tuple[Setting, ...] = ()
    holder: type | None = None
    discrete_because: str = ""


def _about(help: str, metavar: Any = None, elements: tuple[str, ...] = (),
           words: str | None = None) -> dict[str, Any]:  # fmt: skip
    """A `RunSpec` field's own metadata (one the run's objects do not declare)."""
    return {"about": About(help, metavar, elements, words)}


#: The objects whose declared settings and options `RunSpec` takes as its own fields, by
#: their names, in this order (the command line's help order after RunSpec's own).
SPEC_HOLDERS = (Controller, Sampling, Motor, RunSettings)


def _declared_fields(cls: type) -> type:
    """``cls`` with a field for each setting and option `SPEC_HOLDERS` declare (a
    sampling's default None: not given), added before the dataclass is made of it."""
    annotations = dict(inspect.get_annotations(cls))
    for holder in SPEC_HOLDERS:
        settings = {d.field: d for d in declared(holder)}
        choices = {o.field: o for o in options(holder)}
        for f in dataclasses.fields(holder):
            if f.name in settings:
                d = settings[f.name]
                elements = tuple(s.name for s in d.settings) if d.vector else ()
                about = About(d.help, d.metavar, elements, d.words, d.settings, holder,
                              d.discrete_because)  # fmt: skip
                words = d.words
                if holder is Sampling and words is None:  # given or not, its default reads so
                    words = format(d.default)
                about = dataclasses.replace(about, words=words)
                default = None if holder is Sampling else d.default
            elif f.name in choices:
                o = choices[f.name]
                about, default = About(o.help, o.metavar, (), o.words, (), holder), o.default
            else:
                continue
            if f.name == "dt":  # a run's spec also takes "auto"
                default = DEFAULT_DT
            annotations[f.name] = "Any"
            setattr(cls, f.name, field(default=default, metadata={"about": about}))
    cls.__annotations__ = annotations
    return cls


@dataclass(frozen=True)
@_declared_fields
class RunSpec:
    """A run described by its settings (see the module docstring for the table).

    ``None`` means "not given": the run takes the default, and settings that
    only make sense with another one (a rate without the discrete mode, LQR
    weights beside given gains) are refused when given alone. Besides its own
    fields it has one for each setting the run's objects declare (`SPEC_HOLDERS`),
    by the setting's name.
    """

    preset: str | None = field(
        default=None, metadata=_about("shipped parameter set", words=DEFAULT_PRESET)
    )
    params: Path | Params | None = field(
        default=None, metadata=_about("parameter file (TOML)", "FILE", words="")
    )
    trajectory: str | Path | Trajectory = field(
        default=DEFAULT_TRAJECTORY, metadata=_about("trajectory preset or TOML file", "NAME|FILE")
    )
    trajectory_scale: float = field(
        default=TRAJECTORY_SCALE.default,
        metadata={"about": About(TRAJECTORY_SCALE.help, TRAJECTORY_SCALE.metavar,
                                 settings=TRAJECTORY_SCALE.settings)},
    )  # fmt: skip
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
        metadata={"about": About(
            "PID gains instead of the LQR design, V/(rad s), V/rad, V s/rad",
            ("KI", "KP", "KD"), GAIN_NAMES, "the LQR design's",
            tuple(s for d in declared(PIDGains) for s in d.settings),
        )},
    )  # fmt: skip
    Q: tuple[float, float, float] | None = field(
        default=None, metadata={"about": About(
            LQR_WEIGHTS[0].help, LQR_WEIGHTS[0].metavar,
            tuple(s.name for s in LQR_WEIGHTS[0].settings), LQR_WEIGHTS[0].words,
            LQR_WEIGHTS[0].settings,
        )},
    )  # fmt: skip
    R: float | None = field(
        default=None, metadata={"about": About(LQR_WEIGHTS[1].help, words=LQR_WEIGHTS[1].words,
                                               settings=LQR_WEIGHTS[1].settings)},
    )  # fmt: skip
    c_d: float | None = field(
        default=None, metadata={"about": About(LQR_WEIGHTS[2].help, words=LQR_WEIGHTS[2].words,
                                               settings=LQR_WEIGHTS[2].settings)},
    )  # fmt: skip
    design_pose: tuple[float, float, float] | None = field(
        default=None,
        metadata=_about("lqr-coupled: the pose the design linearises at, m", ("X", "Y", "Z"),
                        words="the trajectory's start"),
    )  # fmt: skip
    mode: ControllerMode = field(
        default=ControllerMode.CONTINUOUS,
        metadata=_about("continuous (the paper's) or discrete, sampled at rate with a hold"),
    )
    armature: tuple[float, float, float, float] | None = field(
        default=None,
        metadata={"about": About(
            "armature motor model: ohm, H, N m/A, V s/rad (instead of tau = K_m V)",
            ("R", "L", "KT", "KB"), ARMATURE_NAMES, "tau = K_m V",
            tuple(s for d in declared(Armature) for s in d.settings), Armature,
        )},
    )  # fmt: skip

    if TYPE_CHECKING:  # the declared settings' fields (`_declared_fields`), by name

        def __getattr__(self, name: str) -> Any: ...

    def __post_init__(self) -> None:
        set_ = lambda name, value: object.__setattr__(self, name, value)  # noqa: E731
        for f in dataclasses.fields(self):
            if isinstance(f.default, StrEnum):  # a choice: the member of its string
                set_(f.name, parse_choice(type(f.default), f.name, getattr(self, f.name)))
        if self.preset is not None:
            if self.params is not None:
                raise ParameterError("give the robot as preset or as params, not both")
            if self.preset not in PRESET_NAMES:
                raise ParameterError(
                    f"unknown preset {self.preset!r}; valid presets: {', '.join(PRESET_NAMES)}"
                )
        if isinstance(self.params, str):
            set_("params", Path(self.params))
        if not isinstance(self.allow_unstable_step, bool):
            raise ParameterError(
                f"allow_unstable_step = {self.allow_unstable_step!r} must be true or false"
            )
        set_("seed", checked_seed(self.seed))
        if self.dt == AUTO_STEP:
            pass
        elif isinstance(self.dt, str):
            raise ParameterError(f"dt = {self.dt!r} must be a step in s or {AUTO_STEP!r}")
        for f in dataclasses.fields(self):
            value, about = getattr(self, f.name), f.metadata["about"]
            if value is None or isinstance(value, str | Path | Params | Trajectory | bool):
                continue
            if isinstance(about.metavar, tuple):  # a vector: its count of numbers, each checked
                numbers = _numbers(f.name, value, len(about.metavar), about.settings)
                if about.settings:
                    checks = zip(about.settings, numbers, strict=True)
                    numbers = tuple(s.checked(v) for s, v in checks)
                set_(f.name, numbers)
            elif about.settings:
                set_(f.name, about.settings[0].checked(value))
        self._check_what_goes_together()

    def _check_what_goes_together(self) -> None:
        """Refuse a setting that would do nothing beside the others given."""
        if self.mode is ControllerMode.CONTINUOUS:
            for name, about in _SAMPLING.items():
                value = getattr(self, name)
                if value is not None:
                    unit = about.settings[0].unit
                    raise ParameterError(
                        f"{name} = {shown(value)}{f' {unit}' if unit else ''} is for mode = "
                        f"discrete ({about.discrete_because}): set mode = discrete and a rate, "
                        "or leave it out"
                    )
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

    def held(self, holder: type) -> dict[str, Any]:
        """This spec's values of the fields ``holder`` declares (`SPEC_HOLDERS`), by name;
        a sampling's only where given."""
        names = [name for name, about in _ABOUT.items() if about.holder is holder]
        values = {name: getattr(self, name) for name in names}
        return {k: v for k, v in values.items() if v is not None} if holder is Sampling else values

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
        armature = Armature(*self.armature) if self.armature else None
        motor = Motor(**self.held(Motor), armature=armature)
        design: Any = None
        if self.gains is not None:
            gains: Any = PIDGains(*self.gains)
        elif self.controller is ControllerDesign.PID:
            design = self.single_link_tuning(params)
            gains = design.gains
        else:
            from .design.coupled_lqr import coupled_lqr

            pose = self.design_pose or trajectory.evaluate(np.zeros(1))[0][0]
            design = coupled_lqr(robot, pose, self.Q or PAPER_Q, self._R, motor)
            gains = design.gains
        sampling = None
        if self.mode is ControllerMode.DISCRETE:
            if self.rate is None:
                raise ParameterError(
                    "a discrete controller needs its rate in Hz (rate = ..., e.g. 1000)"
                )
            sampling = Sampling(**self.held(Sampling))
        controller = Controller(gains, sampling, **self.held(Controller))
        run = self.held(RunSettings)
        automatic = run["dt"] == AUTO_STEP
        run["dt"] = DEFAULT_DT if automatic else run["dt"]
        settings = RunSettings(trajectory, controller, motor, **run)
        choice = None
        if automatic:
            from .analysis.step_choice import choose_step

            choice = choose_step(robot, settings)
            settings = choice.settings
        return Run(self, robot, settings, design, choice)

    @property
    def _R(self) -> float:
        return PAPER_R if self.R is None else self.R

    def single_link_model(self, params: Params) -> SingleLinkModel:
        """The paper's single-link model of ``params`` with this spec's damping and K_m."""
        damping = DEFAULT_DAMPING if self.c_d is None else self.c_d
        return SingleLinkModel.from_params(params, c_d=damping, motor_constant=self.K_m)

    def single_link_tuning(self, params: Params) -> LQRTuning:
        """The paper's LQR design on `single_link_model` with this spec's Q and R (`LQRTuning`)."""
        return lqr_pid(self.single_link_model(params), Q=self.Q or PAPER_Q, R=self._R)


#: `RunSpec`'s fields' metadata by name, and the sampling's among them.
_ABOUT: dict[str, About] = {f.name: f.metadata["about"] for f in dataclasses.fields(RunSpec)}
_SAMPLING = {name: about for name, about in _ABOUT.items() if about.holder is Sampling}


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
        return linear_response(self.spec.single_link_model(self.robot.params), gains, t, theta_ref)


def _numbers(
    name: str, value: Any, size: int, settings: tuple[Setting, ...] = ()
) -> tuple[float, ...]:
    """``value`` as ``size`` finite numbers, or a `ParameterError` naming it (a declared
    entry by its own name and rule: ``settings``, one per entry)."""
    if isinstance(value, str) or not hasattr(value, "__len__") or len(value) != size:
        raise ParameterError(f"{name} = {value!r} must be {size} numbers")
    numbers = []
    for k, entry in enumerate(value):
        if isinstance(entry, bool) or not isinstance(entry, int | float | np.number):
            raise ParameterError(f"{name} = {value!r} must be {size} numbers")
        if not math.isfinite(entry):
            raise ParameterError(
                settings[k].message(entry)
                if settings
                else f"{name} = {list(value)!r} must be finite"
            )
        numbers.append(float(entry))
    return tuple(numbers)
