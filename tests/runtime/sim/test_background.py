"""`in_background` (a call in another thread) and the library's thread pools: values and
exceptions handed back, the caller's context kept, and both still working in a forked
child and while the interpreter shuts down."""

from __future__ import annotations

import multiprocessing
import subprocess
import sys
import textwrap

import numpy as np
import pytest

from maryland.runtime.sim.execution.background import in_background
from maryland.runtime.sim.execution.whole_run_c import thread_pool


def test_the_value_and_the_exception_come_back():
    assert in_background(sum, [1, 2, 3]).result() == 6
    with pytest.raises(ValueError, match="invalid literal"):
        in_background(int, "not a number").result()


def test_the_callers_numpy_error_state_is_the_calls():
    with np.errstate(divide="raise"):
        check = in_background(np.divide, np.ones(1), np.zeros(1))
        with pytest.raises(FloatingPointError):
            check.result()


def _in_child() -> int:
    return in_background(sum, [1, 2]).result() + sum(thread_pool(2).map(abs, [-1, -2]))


@pytest.mark.filterwarnings("ignore:This process .* is multi-threaded:DeprecationWarning")
def test_a_forked_child_gets_threads_of_its_own():
    """The parent's pools have started their threads; a child forked after still runs work."""
    assert in_background(sum, [0]).result() == 0 and sum(thread_pool(2).map(abs, [-1, -2])) == 3
    context = multiprocessing.get_context("fork")
    with context.Pool(1) as pool:
        assert pool.apply_async(_in_child).get(timeout=60) == 6


def test_a_call_while_the_interpreter_shuts_down_runs_inline():
    """A thread still working after the main thread has ended: no new pool threads then."""
    script = textwrap.dedent(
        """
        import threading, time
        from maryland.runtime.sim.execution.background import in_background

        def late():
            time.sleep(0.5)  # the main thread has finished by now
            print("late", in_background(sum, [1, 2]).result())

        threading.Thread(target=late).start()
        """
    )
    done = subprocess.run(
        [sys.executable, "-c", script], capture_output=True, text=True, timeout=60
    )
    assert done.returncode == 0, done.stderr
    assert done.stdout.strip() == "late 3"
