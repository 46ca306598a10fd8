"""One closed-loop run of a robot along a trajectory.

Owns trajectories (`trajectory`), the run's settings and their defaults
(`settings`: controller, motor, step, duration), the paper's single-link model
and its LQR-tuned PID gains (`single_link`), the closed loop as a CasADi graph
(`loop_graph`), the per-step inputs of a run (`run_inputs`), the one executor
that runs prepared runs in compiled calls (`executor`), results and metrics
(`result`), `simulate` (one run) and the adaptive high-accuracy reference
integrator (`adaptive`).

May import `..model`, `..errors` and `..fileio`; nothing of the studies,
interop or outputs.
"""
