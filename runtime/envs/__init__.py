"""Gymnasium environments of the robot (`maryland.envs` is their public face).

Owns `batch` (`EnvironmentBatch`: n environments stepped in one call of the
generated C, the task, sensing and reward), `single` (`MarylandEnv`, a
``gymnasium.Env``) and `vector` (`MarylandVectorEnv`, a native
``gymnasium.vector.VectorEnv`` over the lanes). Gymnasium is an optional
dependency (``pip install 'maryland[gym]'``): only these modules import it.

May import the model, the loop contract, one run's machinery (`..sim`) and the
studies' declared boxes and limits; nothing imports it but the public face.
"""
