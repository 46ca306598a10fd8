"""The named choices of a run, as users spell them on the command line, in TOML and in Python.

Each is a `StrEnum`, declared once here: a member is equal to its string
(``ControllerMode.DISCRETE == "discrete"``), so files and options carry the
plain strings, and code compares with members. `parse_choice` turns a user's
string into a member with the one-line error of every other bad setting.
"""

from __future__ import annotations

from enum import StrEnum
from typing import TypeVar

from .errors import ParameterError


class ControllerMode(StrEnum):
    """How the controller runs: the paper's continuous PID, or sampled with a zero-order hold.

    The mode changes the loop's structure (its state and per-step inputs), so
    it decides which generated whole-run C function runs.
    """

    CONTINUOUS = "continuous"
    DISCRETE = "discrete"


class Feedforward(StrEnum):
    """Voltage added from the generated inverse dynamics of the reference."""

    NONE = "none"
    GRAVITY = "gravity"  # the holding torque at p_ref
    COMPUTED_TORQUE = "computed-torque"  # the full inverse dynamics of the reference motion


class EnvironmentTask(StrEnum):
    """What a Gymnasium environment's episode asks of the robot (`..envs`)."""

    TRACK = "track"  # follow a trajectory's joint reference to its end
    REACH = "reach"  # hold a random target in the workspace, drawn at each reset


class ControllerDesign(StrEnum):
    """How a run's controller is designed when its gains are not given."""

    PID = "pid"  # independent-joint PID, LQR on the paper's single-link model
    LQR_COUPLED = "lqr-coupled"  # one coupled PID, LQR on the full model linearised at a pose


class Backend(StrEnum):
    """How a `Robot` evaluates the generated model functions."""

    AUTO = "auto"  # baked if the cache has it, else compiled, else the CasADi VM
    BAKED = "baked"  # the constant-folded build for exactly these parameters
    COMPILED = "compiled"  # the generated C, compiled into the per-user cache
    CASADI_VM = "casadi-vm"  # CasADi's virtual machine: no compiler needed


class Engine(StrEnum):
    """What runs a closed-loop run (`..sim.execution.executor`)."""

    GENERATED = "generated"  # the generated whole-run C, in vector lanes
    CASADI = "casadi"  # CasADi's C for the same step (the reference it is tested against)
    CASADI_VM = "casadi-vm"  # the same step in CasADi's VM (a robot on the casadi-vm backend)


Choice = TypeVar("Choice", bound=StrEnum)


def parse_choice(kind: type[Choice], name: str, value: object) -> Choice:
    """``value`` as a member of ``kind``, or a `ParameterError` naming ``name`` and the valid
    strings."""
    if isinstance(value, str):
        try:
            return kind(value)
        except ValueError:
            pass
    valid = ", ".join(member.value for member in kind)
    raise ParameterError(f"{name} = {value!r}; valid: {valid}")
