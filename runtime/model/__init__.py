"""One robot's compiled model, called from NumPy (the ground floor of the runtime).

Owns the parameter set and its TOML format (`params`, with the shipped
`presets/`), the generated code's manifest (`manifest`), the per-user compile
cache and loader with its CasADi-VM fallback (`compiled`), the batched point
maps (`point_maps`), constant-folded variants (`baked`), the buffered fast call
path (`fastcall`) and `robot.Robot`, the face users hold.

May import `..errors` and `..fileio` only: nothing of the simulation, the
studies or the outputs.
"""
