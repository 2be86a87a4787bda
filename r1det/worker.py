"""A module's long work on one thread of its own, started and stopped by the runtime.

Port handlers, ``update`` and ``respond`` all run under the module's one lock (see :mod:`r1det.module`), so
they must stay short. Work that takes long (scoring frames, training a class) goes to a :class:`Worker`,
created in ``configure`` with :meth:`r1det.module.Module.worker`::

    self.scorer = self.worker(self.score_one, name="scorer", min_interval=0.1)

The runtime starts every worker once ``configure`` has returned and stops them before ``close``. The
worker calls ``step()`` again and again, *outside* the module lock (a long step must not hold up the ports): whatever
a step shares with the handlers needs its own guard (the detector's service has one).
``step()`` returns True when it did something and False when it was idle; it may block a little while
waiting for work (then ``idle_wait`` is 0), otherwise the worker waits ``idle_wait`` seconds before the
next try. Its counters, the duration of the last busy step and ``progress`` (any JSON value a step sets
with :meth:`Worker.report`) show in the module's ``status`` under ``workers``.
"""
from __future__ import annotations

import logging
import threading
import time
from collections.abc import Callable
from typing import Any

log = logging.getLogger(__name__)


class Worker:
    """Calls ``step()`` on its own thread until stopped.

    Args:
        name: shown in status and as the thread name.
        step: one unit of work; True if it did something, False if idle.
        min_interval: seconds from the start of one busy step to the start of the next at least
            (a rate limit, e.g. ``1 / max_rate``; 0: none).
        idle_wait: seconds to wait after an idle step (0 when ``step`` waits for work itself).
        stop_timeout: seconds :meth:`stop` waits for a step in progress to end.
        clock: monotonic seconds (for the step durations in :meth:`info`).
    """

    def __init__(self, name: str, step: Callable[[], bool], min_interval: float = 0.0, idle_wait: float = 0.05,
                 stop_timeout: float = 5.0, clock: Callable[[], float] = time.monotonic) -> None:
        if min_interval < 0 or idle_wait < 0 or stop_timeout < 0:
            raise ValueError("min_interval, idle_wait and stop_timeout must be >= 0 seconds")
        self.name = name
        self.step = step
        self.min_interval = min_interval
        self.idle_wait = idle_wait
        self.stop_timeout = stop_timeout
        self.clock = clock
        self.steps = 0          # steps that did something
        self.idle = 0           # steps that found nothing to do
        self.errors = 0
        self.last_error = ""
        self.last_step_s = 0.0  # duration of the last busy step
        self.progress: Any = None
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None

    @property
    def running(self) -> bool:
        return self._thread is not None and self._thread.is_alive()

    @property
    def stopping(self) -> bool:
        """True once :meth:`stop` was called: a long step may check it to end early."""
        return self._stop.is_set()

    def report(self, progress: Any) -> None:
        """Make ``progress`` (a JSON value, e.g. ``{"have": 40, "need": 150}``) visible in status."""
        self.progress = progress

    def start(self) -> None:
        if self._thread is not None:
            raise RuntimeError(f"worker {self.name} already started")
        self._thread = threading.Thread(target=self._loop, name=f"worker-{self.name}", daemon=True)
        self._thread.start()

    def run_once(self) -> bool:
        """One step on the calling thread, with the worker's bookkeeping (tests; the loop uses it too)."""
        t0 = self.clock()
        try:
            busy = bool(self.step())
        except Exception as e:  # a failing step is counted and logged; the worker goes on
            self.errors += 1
            self.last_error = f"{type(e).__name__}: {e}"
            log.exception("worker %s: step failed", self.name)
            return False
        if busy:
            self.steps += 1
            self.last_step_s = self.clock() - t0
        else:
            self.idle += 1
        return busy

    def _loop(self) -> None:
        while not self._stop.is_set():
            t0 = time.monotonic()
            errors = self.errors
            busy = self.run_once()
            if self.errors > errors:
                self._stop.wait(max(self.idle_wait, 0.1))  # do not spin on a step that keeps failing
            elif busy:
                if self.min_interval:
                    self._stop.wait(max(0.0, self.min_interval - (time.monotonic() - t0)))
            elif self.idle_wait:
                self._stop.wait(self.idle_wait)

    def stop(self) -> bool:
        """Ask the loop to end and wait up to ``stop_timeout`` s for it; False if a step is still running."""
        self._stop.set()
        if self._thread is None or self._thread is threading.current_thread():
            return True
        self._thread.join(self.stop_timeout)
        return not self._thread.is_alive()

    def info(self) -> dict[str, Any]:
        return {"running": self.running, "steps": self.steps, "idle": self.idle, "errors": self.errors,
                "last_error": self.last_error, "last_step_ms": round(1000 * self.last_step_s, 1),
                "progress": self.progress}
