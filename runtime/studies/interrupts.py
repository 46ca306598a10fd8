"""`DeferredSignals`: Ctrl-C and SIGTERM held to a safe point of a long study.

Python raises an interrupt wherever the main thread happens to be: inside a
thread pool's bookkeeping, a lock's release, a Parquet part half written. A
sweep stopped there can leave a pool's threads waiting on a lock nobody will
release (the interpreter then never exits) or a part nobody will read. Held
instead, the signal is acted on between two groups (`DeferredSignals.checkpoint`),
where everything finished is written and nothing is in flight; a second one
is acted on at once, for a user who will not wait for the group in flight.
"""

from __future__ import annotations

import signal
import threading
from types import FrameType, TracebackType

#: The signals a study holds: Ctrl-C, and what timeout, schedulers and containers send.
HELD_SIGNALS = (signal.SIGINT, signal.SIGTERM)


class DeferredSignals:
    """A context in which `HELD_SIGNALS` are held until `checkpoint` (or the context's end).

    A held signal is then handed to the handler that was installed before
    (the interpreter's KeyboardInterrupt, a command's own), or, where that
    was the default action, raised again with it. Signals that were ignored
    stay ignored; off the main thread (where handlers cannot be set) the
    context does nothing and signals act as before.
    """

    def __init__(self) -> None:
        self._previous: dict[int, signal.Handlers | object] = {}
        self._pending: tuple[int, FrameType | None] | None = None

    def __enter__(self) -> DeferredSignals:
        if threading.current_thread() is threading.main_thread():
            for signum in HELD_SIGNALS:
                previous = signal.getsignal(signum)
                if previous is not signal.SIG_IGN and previous is not None:
                    self._previous[signum] = previous
                    signal.signal(signum, self._hold)
        return self

    def _hold(self, signum: int, frame: FrameType | None) -> None:
        if self._pending is not None:  # asked twice: stop now
            self._pending = None
            self._deliver(signum, frame)
        else:
            self._pending = (signum, frame)

    def checkpoint(self) -> None:
        """Act on a held signal here (the previous handler's exception raised from this call)."""
        if self._pending is not None:
            signum, frame = self._pending
            self._pending = None
            self._deliver(signum, frame)

    def _deliver(self, signum: int, frame: FrameType | None) -> None:
        previous = self._previous.get(signum)
        self._restore()
        if callable(previous):
            previous(signum, frame)
        elif previous is signal.SIG_DFL:
            signal.raise_signal(signum)

    def _restore(self) -> None:
        for signum, previous in self._previous.items():
            signal.signal(signum, previous)  # type: ignore[arg-type]
        self._previous = {}

    def __exit__(
        self,
        kind: type[BaseException] | None,
        error: BaseException | None,
        traceback: TracebackType | None,
    ) -> None:
        if kind is None:
            self.checkpoint()  # one that came during the last group: acted on as usual
        self._restore()
