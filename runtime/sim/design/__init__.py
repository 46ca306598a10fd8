"""Controller gains from models: the paper's single-link LQR-tuned PID (`.single_link`)
and the coupled LQR on the linearised full model (`.coupled_lqr`).

May import `..setup`.
"""
