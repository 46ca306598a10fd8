"""Many runs and maps: batches, experiment designs, sweeps, weight search, workspace.

Owns `batch` (variants of one run through the shared executor), `designs`
(grid, random and Latin-hypercube tables), `sweep` (studies from a TOML file,
resumable, local or on Dask), `weight_search` (LQR weights searched on the
nonlinear loop) and `workspace` (reachability and conditioning on a grid).

May import `..sim`, `..model`, `..errors` and `..fileio`; never the outputs
(pictures are drawn there, from what these return).
"""
