"""The runtime: everything that runs the generated model, with no SymPy.

Floors, each a subpackage whose ``__init__`` says what it owns and what it may
import; imports run downwards only:

    cli/        the ``maryland`` command: one module per group of subcommands
    outputs/    results files, plots, the HTML report, animations
    studies/    many runs: batches, experiment designs, sweeps, weight search, workspace maps
    interop/    MJCF export and the MuJoCo runner
    sim/        one closed-loop run: trajectories, settings, LQR-PID design, the run's
                inputs, the run executor, results, the adaptive reference integrator
    loop/       the closed loop as the generated code and the simulator share it: loop
                structures, named layouts, the metric list, the CasADi graph
    model/      one robot's compiled model: parameters, manifest, compile cache, fast calls,
                point maps, baked variants, `Robot`

`errors` (every error class), `fileio` (atomic writes), `version` (the
installed version) and `choices` (the named choices: controller mode,
feedforward, engine, backend) are the ground all floors stand on. ``derive/``
(beside the runtime) imports the model, the loop and the ground only.
"""
