"""`in_background`: one call run in another thread while the caller goes on.

For work that overlaps a compiled call (ctypes releases the GIL). The threads
are a pool's (a thread started per call cost a first run about 1.5 ms more),
started anew in a forked child, as many as the cores so that callers on
several threads do not queue behind each other, and the call runs inline
once the interpreter is shutting down (no new threads then). The caller's
context (NumPy's error state, warning filters where they are context-local)
is the call's.
"""

from __future__ import annotations

import contextvars
import functools
import os
from collections.abc import Callable
from concurrent.futures import Future, ThreadPoolExecutor
from typing import Any, TypeVar

T = TypeVar("T")


@functools.cache
def _pool() -> ThreadPoolExecutor:
    return ThreadPoolExecutor(
        max_workers=os.cpu_count() or 1, thread_name_prefix="maryland-background"
    )


# A forked child has none of its parent's threads: its pool starts anew.
os.register_at_fork(after_in_child=_pool.cache_clear)


def in_background(function: Callable[..., T], *args: Any) -> Future[T]:
    """``function(*args)`` in another thread, the caller's context copied; its future.

    Parameters
    ----------
    function : callable
    *args
        Its arguments.

    Returns
    -------
    concurrent.futures.Future
        Done already where the interpreter is shutting down (the call ran here).
    """
    context = contextvars.copy_context()
    try:
        return _pool().submit(context.run, function, *args)
    except RuntimeError:  # "cannot schedule new futures after (interpreter) shutdown"
        done: Future[T] = Future()
        try:
            done.set_result(function(*args))
        except Exception as exc:  # handed to the caller by the future, as a thread's would be
            done.set_exception(exc)
        return done
