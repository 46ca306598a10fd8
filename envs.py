"""Gymnasium environments of the robot: ``import maryland.envs`` registers them.

``gymnasium.make("maryland/Track-v0")`` (the paper trajectory, or ``trajectory=`` a
file) and ``gymnasium.make("maryland/Reach-v0")`` (random targets) give a
`MarylandEnv`; ``gymnasium.make_vec(..., num_envs=N,
vectorization_mode="vector_entry_point")`` or `MarylandVectorEnv` directly gives N
environments stepping in the lanes of the generated C. Needs Gymnasium (``pip install
'maryland[gym]'``; the test extra has it). What a step does, and every option:
`maryland.runtime.envs.environment_batch`.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import gymnasium

from .runtime.choices import EnvironmentTask
from .runtime.envs.environment_batch import EnvironmentBatch, EnvironmentOptions
from .runtime.envs.single import MarylandEnv
from .runtime.envs.vector import MarylandVectorEnv
from .runtime.errors import ParameterError

__all__ = ["ENVIRONMENT_IDS", "EnvironmentBatch", "EnvironmentOptions", "MarylandEnv",
           "MarylandVectorEnv"]  # fmt: skip

#: The registered ids and their task (an id's task is fixed: ``task=`` is refused).
ENVIRONMENT_IDS = {
    "maryland/Track-v0": EnvironmentTask.TRACK,
    "maryland/Reach-v0": EnvironmentTask.REACH,
}


def _of_task(kind: type, env_id: str, task: EnvironmentTask) -> Callable[..., Any]:
    """``kind`` made with ``task``, refusing another one under ``env_id``."""

    def make(*args: Any, **options: Any) -> Any:
        if "task" in options:
            raise ParameterError(f"{env_id} is the {task} task: leave out task=")
        return kind(*args, task=task, **options)

    return make


for _id, _task in ENVIRONMENT_IDS.items():
    if _id not in gymnasium.registry:
        gymnasium.register(
            id=_id,
            entry_point=_of_task(MarylandEnv, _id, _task),
            vector_entry_point=_of_task(MarylandVectorEnv, _id, _task),
        )
