"""Gymnasium environments of the robot: ``import maryland.envs`` registers them.

``gymnasium.make("maryland/Track-v0")`` (the paper trajectory, or ``trajectory=`` a
file) and ``gymnasium.make("maryland/Reach-v0")`` (random targets) give a
`MarylandEnv`; ``gymnasium.make_vec(..., num_envs=N,
vectorization_mode="vector_entry_point")`` or `MarylandVectorEnv` directly gives N
environments stepping in the lanes of the generated C. Needs ``pip install
'maryland[gym]'``. What a step does: `maryland.runtime.envs.batch`.
"""

from __future__ import annotations

import gymnasium

from .runtime.envs.batch import EnvironmentBatch, EnvironmentOptions
from .runtime.envs.single import MarylandEnv
from .runtime.envs.vector import MarylandVectorEnv

__all__ = ["ENVIRONMENT_IDS", "EnvironmentBatch", "EnvironmentOptions", "MarylandEnv",
           "MarylandVectorEnv"]  # fmt: skip

#: The registered ids and their task.
ENVIRONMENT_IDS = {"maryland/Track-v0": "track", "maryland/Reach-v0": "reach"}

for _id, _task in ENVIRONMENT_IDS.items():
    if _id not in gymnasium.registry:
        gymnasium.register(
            id=_id,
            entry_point="maryland.envs:MarylandEnv",
            vector_entry_point="maryland.envs:MarylandVectorEnv",
            kwargs={"task": _task},
        )
