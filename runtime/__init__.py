"""The runtime: everything that runs the generated model, with no SymPy.

Floors, each a subpackage whose ``__init__`` says what it owns and what it may
import; imports run downwards only:

    cli/        the ``maryland`` command: one module per group of subcommands
    outputs/    results files, plots, the HTML report, animations
    studies/    many runs: batches, experiment designs, sweeps, weight search, workspace maps
    interop/    MJCF export and the MuJoCo runner
    sim/        one closed-loop run: trajectories, settings, LQR-PID design, the loop graph,
                the run executor, results and metrics, the adaptive reference integrator
    model/      one robot's compiled model: parameters, manifest, compile cache, fast calls,
                point maps, baked variants, `Robot`

`errors` (every error class), `fileio` (atomic writes) and `version` (the
installed version) are the ground all floors stand on.
"""
