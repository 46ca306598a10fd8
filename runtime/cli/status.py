"""The ``maryland`` command's exit statuses, one meaning each (README lists them)."""

#: A user error (one line on stderr naming the bad value), a bug in this package (one line;
#: MARYLAND_DEBUG=1 for the traceback), an interrupt (Ctrl-C), a closed pipe (``| head``),
#: a termination (SIGTERM: what timeout, batch schedulers and containers send).
USER_ERROR, INTERNAL_ERROR, INTERRUPTED, BROKEN_PIPE, TERMINATED = 2, 3, 130, 141, 143
