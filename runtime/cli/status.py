"""The ``maryland`` command's exit statuses, one meaning each (README lists them)."""

#: A user error, refused before the work (one line on stderr naming the bad value); the
#: work ran and its answer is not one to use (a run that diverged, a fit that failed, no
#: tuning candidate that met the constraints: one line saying why, and nothing written
#: that recommends it); a bug in this package (one line; MARYLAND_DEBUG=1 for the
#: traceback), an interrupt (Ctrl-C), a closed pipe (``| head``), a termination (SIGTERM:
#: what timeout, batch schedulers and containers send).
USER_ERROR, WORK_FAILED, INTERNAL_ERROR = 2, 4, 3
INTERRUPTED, BROKEN_PIPE, TERMINATED = 130, 141, 143
