"""One closed-loop run of a robot along a trajectory.

Owns trajectories (`trajectory`), the run's settings and their defaults
(`settings`: controller, motor, step, duration), the paper's single-link model
and its LQR-tuned PID gains (`single_link`), the per-step inputs of a run
(`run_inputs`), the compiled whole-run C (`run_library`), the one executor
that runs prepared runs in compiled calls (`executor`), results (`result`),
`simulate` (one run) and the adaptive high-accuracy reference integrator
(`adaptive`). The closed loop itself, its layouts and its metrics are
`..loop`'s.

May import `..loop`, `..model` and the ground; nothing of the studies,
interop or outputs.
"""
