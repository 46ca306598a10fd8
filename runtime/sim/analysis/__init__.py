"""What a run's loop is and does, short of running it: the loop's Jacobians
(`.loop_jacobians`), its linearisation and RK4's stable step (`.linearisation`), the
step check and ``--dt auto`` (`.step_check`, `.step_choice`), stability margins
(`.margins`), why a run diverged (`.diagnosis`), exact gradients of a run's cost
(`.gradients`) and the adaptive reference integrator (`.adaptive_reference`).

May import `..setup`, `..design` and `..execution`.
"""
