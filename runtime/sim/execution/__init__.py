"""Running prepared runs: the compiled whole-run C (`.whole_run_c`), the per-step
inputs of a run (`.inputs`), the noise's draws (`.noise`), the one executor
(`.executor`), what a run gives back (`.result`), a call run in the background
(`.background`).

May import `..setup`; nothing of `..design` or `..analysis`.
"""
