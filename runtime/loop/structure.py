"""What changes the generated step, and the named layouts of its vectors.

A closed-loop step is one function (x, u, params, constants) -> (x_next, y)
(`.graph.build_step`); its `LoopStructure` (controller mode, armature, coupled
gains) fixes the blocks of each vector, which everyone reads by name:

- ``state``: what the step carries from one row to the next;
- ``inputs`` (u): what it reads at each row, the joint reference at each
  stage time (continuous) or the held sample (discrete), and ``p_ref``;
- ``constants``: the run's settings the step reads, named as the settings are
  (`..sim.setup.settings`): gains, ``voltage_limit``, the motor, ``dt`` and the
  controller's ``period`` and ``derivative_filter``;
- `OUTPUTS` (y), the same for every structure.

The joint reference of a task-space point comes from a point map
(`.graph.build_reference`) whose outputs are `REFERENCE` (and
`FEEDFORWARD_REFERENCE` with the inverse dynamics).
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from functools import cached_property

import numpy as np

from ..choices import ControllerMode
from ..model.params import with_friction
from .layout import Layout
from .settings import (
    MAX_DELAY_SAMPLES,
    Armature,
    Controller,
    Motor,
    Sampling,
    Setting,
    declared,
)

#: The step's outputs at the start of each step (its ``y``).
OUTPUTS = Layout(
    (
        ("theta1", 3),  # rad
        ("error", 3),  # theta_ref - theta1, rad
        ("voltage", 3),  # V
        ("tau", 3),  # N m
        ("lam", 3),  # N/m
        ("residual", 1),  # max_i |Gamma_i|, m^2
        ("position_error", 3),  # p_ref - p, m (the platform's tracking error)
    )
)

#: The point map's outputs for one point (p, p_dot, p_ddot) of a task-space reference:
#: theta1 (rad) and theta1_dot = J p_dot (rad/s) from the IK, and the IK's reach
#: (cos theta3, cos theta2 per limb: reachable where both are in [-1, 1]).
REFERENCE = Layout((("theta1", 3), ("theta1_dot", 3), ("reach", 6)))
#: With feedforward also the holding torque at p and the computed torque (N m).
FEEDFORWARD_REFERENCE = REFERENCE.extended(("tau_hold", 3), ("tau_computed", 3))
#: The point map's input: a reference point (p, p_dot, p_ddot), m, m/s, m/s^2.
REFERENCE_POINT = Layout((("p", 3), ("p_dot", 3), ("p_ddot", 3)))

#: RK4's stage times within a step, for the continuous controller's reference.
STAGES = ("t0", "t_half", "t1")
#: The joint reference the continuous controller reads at each stage.
STAGE_REFERENCE = Layout((("theta_ref", 3), ("theta_dot_ref", 3), ("v_ff", 3)))

#: The constants the loop reads besides the declared settings (`.settings`): the RK4 step
#: and the discrete controller's period, s.
TIMING, PERIOD = ("dt", 1), ("period", 1)
#: The environments' plant (`..graph.build_environment_step`, `..graph.build_environment_
#: observation`): its state, the platform's position (m) and velocity (m/s) ...
ENVIRONMENT_STATE = Layout((("p", 3), ("p_dot", 3)))
#: ... what it reads of the settings (the ideal motor and its driver's torque limit, the
#: RK4 step, the encoder and the noise's standard deviation, as the loop's constants) ...
ENVIRONMENT_CONSTANTS = Layout(
    (("K_m", 1), ("torque_limit", 1), TIMING, ("encoder_counts", 1), ("noise_std", 1))
)
#: ... and what it observes at a state: the angles the controller would read (noise and
#: encoder), the true ones (rad), their rates (rad/s) and the IK's reach (`REFERENCE`'s).
ENVIRONMENT_OBSERVED = Layout(
    (("theta1_measured", 3), ("theta1", 3), ("theta1_dot", 3), ("reach", 6))
)
#: The C name of the environments' step (``generated/maryland_run.c``).
ENVIRONMENT_FUNCTION = "maryland_environment_step"


@dataclass(frozen=True)
class LoopStructure:
    """What changes the generated step (values such as gains are inputs instead).

    Parameters
    ----------
    mode : ControllerMode
    armature : bool
        The armature motor model (a current state per motor).
    coupled : bool
        Gain matrices (`..sim.setup.settings.CoupledGains`) instead of K_i, K_p, K_d.
    ideal : bool
        The ideal robot's specialisation, which the whole-run C carries beside the
        general step: frictionless joints (the friction entries replaced by zero
        torques; CasADi drops the zero terms), an unlimited driver and (discrete) the
        angle measured as it is, at once, so that an ideal robot's step is the one
        without them operation for operation and its numbers do not move with the C
        compiler's contractions around their terms (`needs_general` says which runs it
        cannot take). Every other graph reads friction, limits and sensing from the
        parameters and constants (False). The layouts do not depend on it: the ideal
        step carries the delay line unchanged and reads no noise.
    """

    mode: ControllerMode = ControllerMode.CONTINUOUS
    armature: bool = False
    coupled: bool = False
    ideal: bool = False

    def __post_init__(self) -> None:
        object.__setattr__(self, "mode", ControllerMode(self.mode))

    @property
    def name(self) -> str:
        """``continuous``, ``discrete_armature``, ...: names its generated run."""
        return (
            self.mode
            + ("_armature" if self.armature else "")
            + ("_coupled" if self.coupled else "")
            + ("_ideal" if self.ideal else "")
        )

    @property
    def symbol(self) -> str:
        """The C name of its whole-run function (``generated/maryland_run.c``)."""
        return f"maryland_run_closed_loop_{self.name}"

    @property
    def stages(self) -> tuple[str, ...]:
        """The times within a step the reference is read at."""
        return STAGES if self.mode is ControllerMode.CONTINUOUS else STAGES[:1]

    @cached_property  # (a layout per structure: built once)
    def state(self) -> Layout:
        """What the step carries over, 3 entries per block."""
        names = ["p", "p_dot"]
        if self.armature:
            names.append("current")
        names.append("integral")
        if self.mode is ControllerMode.DISCRETE:
            names += ["error_previous", "derivative", "voltage_held"]
        blocks = [(name, 3) for name in names]
        if self.mode is ControllerMode.DISCRETE:  # the delay line, the next due first
            blocks.append(("voltage_pending", 3 * MAX_DELAY_SAMPLES))
        return Layout(tuple(blocks))

    @cached_property
    def inputs(self) -> Layout:
        """Per-step inputs: the continuous controller's `STAGE_REFERENCE` at each stage, or
        the discrete one's sample (``tick`` 1 at a controller sample, else 0, and ``noise``,
        the measurement noise's standard normal draw of that sample, scaled by the
        ``noise_std`` constant); ``p_ref`` at the step's start, for the platform error the
        step reports."""
        if self.mode is ControllerMode.CONTINUOUS:
            blocks = [
                (f"{name}_{stage}", width)
                for stage in STAGES
                for name, width in STAGE_REFERENCE.blocks
            ]
            return Layout((*blocks, ("p_ref", 3)))
        return Layout((("theta_ref", 3), ("v_ff", 3), ("tick", 1), ("p_ref", 3), ("noise", 3)))

    @cached_property
    def gains(self) -> Layout:
        """The gains among the constants: K_i, K_p, K_d, or the 27 matrix entries
        ``G_i_jk`` (row j: motor, column k: limb error), G_i, then G_p, then G_d."""
        if not self.coupled:
            return Layout((("K_i", 1), ("K_p", 1), ("K_d", 1)))
        return Layout(
            tuple((f"G_{term}_{j}{k}", 1) for term in "ipd" for j in range(3) for k in range(3))
        )

    @property
    def traits(self) -> tuple[bool, bool, bool]:
        """(discrete, independent-joint PID, armature): what `..settings.Presence` asks."""
        return self.mode is ControllerMode.DISCRETE, not self.coupled, self.armature

    def reads(self, setting: Setting) -> bool:
        """Whether this structure's step reads ``setting`` as a constant."""
        return setting.constant is not None and setting.constant.holds(*self.traits)

    def read(self, holder: type) -> tuple[Setting, ...]:
        """The settings of ``holder``'s fields that this structure's step reads as constants,
        in field order (the motor's armature at its field)."""
        found: list[Setting] = []
        for name in (f.name for f in dataclasses.fields(holder)):
            if holder is Motor and name == "armature":
                found += self.read(Armature)
            for declaration in declared(holder):
                if declaration.field == name:
                    found += [s for s in declaration.settings if self.reads(s)]
        return tuple(found)

    @cached_property
    def constants(self) -> Layout:
        """What the step reads of the run's settings, one entry each: the gains, the
        controller's and the motor's declared settings it reads, the step and, discrete,
        the period and the sampling's."""
        blocks = [
            *self.gains.blocks,
            *((s.name, 1) for s in (*self.read(Controller), *self.read(Motor))),
        ]
        blocks.append(TIMING)
        if self.mode is ControllerMode.DISCRETE:
            blocks += [PERIOD, *((s.name, 1) for s in self.read(Sampling))]
        return Layout(tuple(blocks))


def period_entries(structure: LoopStructure) -> tuple[int, int] | None:
    """Where ``structure``'s constants hold the discrete controller's period and the step
    (s), or None for the continuous controller (a sample every step)."""
    if structure.mode is not ControllerMode.DISCRETE:
        return None
    return structure.constants["period"].start, structure.constants["dt"].start


def limit_entries(structure: LoopStructure) -> tuple[int, int]:
    """Where ``structure``'s constants hold the voltage limit (V) and the step (s): what
    `..loop.metrics.Reduction.LONGEST_AT_LIMIT` reads."""
    return structure.constants["voltage_limit"].start, structure.constants["dt"].start


def noise_entries(structure: LoopStructure) -> tuple[int, int] | None:
    """Where ``structure``'s inputs hold the measurement noise block and the controller's
    sample flag (``tick``), or None for a step that reads no noise."""
    if "noise" not in structure.inputs:
        return None
    return structure.inputs["noise"].start, structure.inputs["tick"].start


def period_steps_of(structure: LoopStructure, constants: np.ndarray) -> int:
    """Steps per controller period of the run of ``constants`` (one row)."""
    entries = period_entries(structure)
    return 1 if entries is None else round(constants[entries[0]] / constants[entries[1]])


def needs_general(
    structure: LoopStructure, params: np.ndarray, constants: np.ndarray
) -> np.ndarray:
    """Which runs of ``structure`` its ideal specialisation cannot run: joints with friction
    (``params``, (n, len(PARAM_NAMES))), or a constant off the value the ideal step assumes
    (`..settings.Setting.ideal`: a finite driver limit, imperfect sensing) (``constants``,
    (n, ``structure.constants.width``)); bool (n,)."""
    rows = with_friction(params)
    layout = structure.constants
    for setting in IDEAL_ASSUMES:
        if setting.name in layout:
            rows = rows | (constants[:, layout[setting.name]] != setting.ideal).any(axis=1)
    return rows


#: The constants whose values the ideal step assumes (`..settings.Setting.ideal`).
IDEAL_ASSUMES = tuple(
    s for holder in (Controller, Motor, Armature, Sampling)
    for d in declared(holder) for s in d.settings if s.ideal is not None
)  # fmt: skip


#: Every structure the code generator writes a whole-run C function for: the
#: independent-joint PID's, general and ideal. Coupled structures run on CasADi's C
#: (`..sim.execution.executor`).
LOOP_STRUCTURES = tuple(
    LoopStructure(mode, armature, ideal=ideal)
    for mode in ControllerMode
    for armature in (False, True)
    for ideal in (False, True)
)
