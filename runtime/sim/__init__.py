"""One closed-loop run of a robot along a trajectory: what it is, how it runs, what it does.

Its rooms, bottom up (each imports only those before it; `tests/test_layers.py`
holds them to it):

- `.setup`: what a run is made of, its trajectory and settings;
- `.design`: controller gains from models (the paper's single-link LQR-PID, the
  coupled LQR);
- `.execution`: prepared runs through the compiled whole-run C: the per-step
  inputs, the noise's draws, the one executor, the results;
- `.analysis`: the loop linearised, the step check and ``--dt auto``, margins,
  divergence diagnosis, exact gradients, the adaptive reference integrator;

and at the top `.run_spec` (`RunSpec`: a run as a user says it), `.simulate` (one
run) and `.python_control` (the loop as python-control systems). The closed loop
itself, its layouts and its metrics are `..loop`'s.

May import `..loop`, `..model` and the ground; nothing of the studies,
interop or outputs.
"""
