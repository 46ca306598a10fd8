"""`MarylandVectorEnv`: N environments as a native ``gymnasium.vector.VectorEnv``, one call
of the generated C per step for all of them."""

from __future__ import annotations

import numbers
from pathlib import Path
from typing import Any

import gymnasium
import numpy as np
from gymnasium.utils import seeding
from gymnasium.vector import AutoresetMode
from gymnasium.vector.utils import batch_space

from ..loop.structure import ENVIRONMENT_OBSERVED
from ..model.params import DEFAULT_PRESET, Params
from .environment_batch import EnvironmentBatch, EnvironmentOptions
from .single import (
    action_space,
    checked_action,
    observation_space,
    refuse_reset_options,
    step_info,
)


def _seeds(seed: int | list[int | None] | None, n: int) -> list[int | None]:
    """Environment i's seed: ``seed + i`` for an int (Gymnasium's own vector environments'
    rule), a list's entry i, or None (fresh entropy) for each."""
    if seed is None:
        return [None] * n
    if isinstance(seed, numbers.Integral) and not isinstance(seed, bool | np.bool_):
        return [int(seed) + i for i in range(n)]
    whole = [s is None or (isinstance(s, numbers.Integral) and not isinstance(s, bool))
             for s in (seed if isinstance(seed, list | tuple) else [])]  # fmt: skip
    if isinstance(seed, list | tuple) and len(seed) == n and all(whole):
        return [None if s is None else int(s) for s in seed]
    raise gymnasium.error.Error(
        f"seed = {seed!r}; valid: None, an int, or a list of {n} ints (one per environment)"
    )


class MarylandVectorEnv(gymnasium.vector.VectorEnv):
    """N environments of `.single.MarylandEnv` in the lanes of the generated C.

    Environment i behaves as a `MarylandEnv` reset with seed ``seed + i`` and then
    reset after every episode's end without a seed, step for step (the tests check it).
    Autoreset is Gymnasium's ``next-step`` mode: the step after an episode's end resets
    that environment (its action is ignored, its reward 0, its flags False).

    Parameters
    ----------
    num_envs : int
    robot : Params, str or Path
        As `MarylandEnv`'s.
    threads : int
        Threads the plant's call is split over (default 1; each a core's worth).
    render_mode : None
    **options
        `.environment_batch.EnvironmentOptions`' fields.
    """

    metadata: dict[str, Any] = {  # noqa: RUF012 - Gymnasium's own declaration
        "render_modes": [],
        "autoreset_mode": AutoresetMode.NEXT_STEP,
    }

    def __init__(
        self,
        num_envs: int,
        robot: Params | str | Path = DEFAULT_PRESET,
        threads: int = 1,
        render_mode: None = None,
        **options: Any,
    ) -> None:
        if render_mode is not None:
            raise ValueError(f"render_mode = {render_mode!r}; valid: None (no rendering)")
        self.options = EnvironmentOptions.of(options)
        self._batch = EnvironmentBatch(num_envs, robot, self.options, threads)
        self.num_envs = self._batch.n
        self.render_mode = render_mode
        self.single_action_space = action_space()
        self.single_observation_space = observation_space(self._batch)
        self.action_space = batch_space(self.single_action_space, self.num_envs)
        self.observation_space = batch_space(self.single_observation_space, self.num_envs)
        self._generators: list[np.random.Generator] = []
        self._ended = np.zeros(self.num_envs, dtype=bool)
        self._everyone = np.ones(self.num_envs, dtype=bool)

    def reset(
        self,
        *,
        seed: int | list[int | None] | None = None,
        options: dict[str, Any] | None = None,
    ) -> tuple[np.ndarray, dict[str, Any]]:
        refuse_reset_options(options)
        seeds = _seeds(seed, self.num_envs)
        if seed is not None or not self._generators:
            self._generators = [seeding.np_random(s)[0] for s in seeds]
        rows = np.arange(self.num_envs)
        observation, observed = self._batch.reset(rows, self._generators)
        self._ended[:] = False
        info = step_info(self._batch, observed, slice(None))
        return observation, {**info, **{f"_{key}": self._everyone.copy() for key in info}}

    def step(
        self, actions: Any
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, dict[str, Any]]:
        if not self._generators:
            raise gymnasium.error.ResetNeeded("step() before reset(): call reset() first")
        array = checked_action(actions, (self.num_envs, 3))
        observation, reward, terminated, truncated, observed = self._batch.step(array)
        info = step_info(self._batch, observed, slice(None))
        if self._ended.any():  # next-step autoreset of the episodes the last step ended
            rows = np.flatnonzero(self._ended)
            fresh, observed_fresh = self._batch.reset(rows, [self._generators[i] for i in rows])
            observation[rows] = fresh
            reward[rows], terminated[rows], truncated[rows] = 0.0, False, False
            info["theta1"][rows] = observed_fresh[:, ENVIRONMENT_OBSERVED["theta1"]]
            info["p"][rows], info["steps"][rows] = self._batch.state[rows, :3], 0
        self._ended = terminated | truncated
        info.update({f"_{key}": self._everyone.copy() for key in list(info)})
        return observation, reward, terminated, truncated, info
