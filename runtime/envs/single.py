"""`MarylandEnv`: one environment of the robot as a ``gymnasium.Env``."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import gymnasium
import numpy as np
from gymnasium import spaces

from ..errors import ParameterError
from ..loop.structure import ENVIRONMENT_OBSERVED
from ..model.params import DEFAULT_PRESET, Params
from .environment_batch import EnvironmentBatch, EnvironmentOptions


def checked_action(action: Any, shape: tuple[int, ...]) -> np.ndarray:
    """``action`` as a float64 array of ``shape``, or `gymnasium.error.InvalidAction`
    naming what it was and what is valid (finite numbers; [-1, 1] is clipped to)."""
    try:
        array = np.asarray(action, dtype=np.float64)
    except (TypeError, ValueError):
        raise gymnasium.error.InvalidAction(
            f"action = {action!r} is not numeric; give {shape} numbers in [-1, 1]"
        ) from None
    if array.shape != shape:
        raise gymnasium.error.InvalidAction(
            f"action of shape {array.shape}; it must be {shape}: voltages / voltage_limit, "
            "in [-1, 1]"
        )
    finite = np.isfinite(array)
    if not finite.all():
        where = tuple(int(k) for k in np.unravel_index(int(np.argmin(finite)), array.shape))
        raise gymnasium.error.InvalidAction(
            f"action{list(where)} = {array[where]} is not finite; give numbers in [-1, 1] "
            "(voltages / voltage_limit)"
        )
    return array


def refuse_reset_options(options: dict[str, Any] | None) -> None:
    """A reset takes no options (the environment's are its constructor's)."""
    if options:
        raise ParameterError(
            f"reset options {sorted(options)}: there are none (give the environment's "
            "options when making it)"
        )


def action_space() -> spaces.Box:
    """One environment's action: the three voltages over ``voltage_limit``."""
    return spaces.Box(-1.0, 1.0, shape=(3,), dtype=np.float64)


def observation_space(batch: EnvironmentBatch) -> spaces.Box:
    """One environment's observation (`.environment_batch.OBSERVATION`)."""
    return spaces.Box(batch.low, batch.high, dtype=np.float64)


def step_info(batch: EnvironmentBatch, observed: np.ndarray, rows: Any) -> dict[str, Any]:
    """What a step (or a reset) reports beside the observation: the true angles (rad), the
    platform's position (m) and the steps since the reset."""
    return {
        "theta1": observed[rows, ENVIRONMENT_OBSERVED["theta1"]],
        "p": batch.state[rows, :3].copy(),
        "steps": batch.steps[rows].copy(),
    }


def reset_info(batch: EnvironmentBatch, observed: np.ndarray, row: int) -> dict[str, Any]:
    """`step_info` of environment ``row`` just reset (``observed``: the reset's rows)."""
    return {
        "theta1": observed[0, ENVIRONMENT_OBSERVED["theta1"]],
        "p": batch.state[row, :3].copy(),
        "steps": int(batch.steps[row]),
    }


class MarylandEnv(gymnasium.Env):
    """The robot tracking a trajectory or reaching targets (`.environment_batch` says how), one
    environment; registered as ``maryland/Track-v0`` and ``maryland/Reach-v0``.

    Parameters
    ----------
    robot : Params, str or Path
        A preset's name (default `..model.params.DEFAULT_PRESET`), a parameter TOML file or
        `Params`.
    render_mode : None
        No rendering (Gymnasium's keyword, accepted as None).
    **options
        `.environment_batch.EnvironmentOptions`' fields (``task``, ``trajectory``, ``period``,
        ``noise_std``...).
    """

    metadata: dict[str, Any] = {  # noqa: RUF012 - Gymnasium's own declaration
        "render_modes": []
    }

    def __init__(
        self, robot: Params | str | Path = DEFAULT_PRESET, render_mode: None = None, **options: Any
    ) -> None:
        if render_mode is not None:
            raise ValueError(f"render_mode = {render_mode!r}; valid: None (no rendering)")
        self.options = EnvironmentOptions.of(options)
        self._batch = EnvironmentBatch(1, robot, self.options)
        self.action_space = action_space()
        self.observation_space = observation_space(self._batch)
        self.render_mode = render_mode
        self._ended = True  # no episode yet: step needs a reset first

    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[np.ndarray, dict[str, Any]]:
        refuse_reset_options(options)
        super().reset(seed=seed)
        observation, observed = self._batch.reset(np.array([0]), [self.np_random])
        self._ended = False
        return observation[0], reset_info(self._batch, observed, 0)

    def step(self, action: Any) -> tuple[np.ndarray, float, bool, bool, dict[str, Any]]:
        if self._ended:
            raise gymnasium.error.ResetNeeded(
                "step() before reset() or after the episode ended: call reset()"
            )
        array = checked_action(action, (3,))
        observation, reward, terminated, truncated, observed = self._batch.step(array[None])
        self._ended = bool(terminated[0] or truncated[0])
        info = step_info(self._batch, observed, 0)
        return observation[0], float(reward[0]), bool(terminated[0]), bool(truncated[0]), info

    def render(self) -> None:
        """Nothing to render (``render_mode`` None): None, as Gymnasium specifies."""
        return None
