"""Other tools' formats: the MJCF (MuJoCo) export and a MuJoCo runner to compare with.

Owns `mjcf` (the model as MuJoCo XML, Tsai's point masses, soft loop
closures) and `mujoco_run` (the exported model stepped in MuJoCo, the
open-loop cross-validation). MuJoCo itself is optional and imported on use.

May import `..model`, `..errors` and `..fileio`.
"""
