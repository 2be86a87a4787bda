"""The runtime's worker: steps off the caller's thread, counts busy, idle and failed steps, reports
progress, rate-limits busy steps and stops on request."""
from __future__ import annotations

import threading

import pytest

from r1det.worker import Worker
from tests.helpers import Clock


def test_run_once_counts_busy_idle_and_failed_steps():
    clock = Clock()
    results = iter([True, False, "boom", True])

    def step() -> bool:
        r = next(results)
        if r == "boom":
            raise RuntimeError("disk full")
        clock.t += 0.25  # this step took 250 ms
        return bool(r)

    w = Worker("w", step, clock=clock)
    assert w.run_once() and w.info()["last_step_ms"] == 250.0
    assert not w.run_once()
    assert not w.run_once()  # the exception is counted, not raised
    assert w.run_once()
    info = w.info()
    assert (info["steps"], info["idle"], info["errors"]) == (2, 1, 1)
    assert info["last_error"] == "RuntimeError: disk full" and not info["running"]
    w.report({"have": 3, "need": 8})
    assert w.info()["progress"] == {"have": 3, "need": 8}


def test_the_thread_steps_until_stopped():
    reached = threading.Event()
    seen_threads = set()

    def step() -> bool:
        seen_threads.add(threading.current_thread().name)
        if w.steps >= 3:
            reached.set()
        return True

    w = Worker("scorer", step, min_interval=0.001)
    w.start()
    assert w.running
    with pytest.raises(RuntimeError, match="already started"):
        w.start()
    assert reached.wait(10), "the worker did not step"
    assert w.stop() and not w.running
    assert seen_threads == {"worker-scorer"}
    n = w.steps
    assert w.stop() and w.steps == n  # stopped for good


def test_a_step_still_running_is_reported_by_stop():
    inside, release = threading.Event(), threading.Event()

    def step() -> bool:
        inside.set()
        release.wait(10)
        return True

    w = Worker("slow", step, stop_timeout=0.05)
    w.start()
    assert inside.wait(10)
    assert w.stopping is False
    assert w.stop() is False and w.stopping  # the step did not end within stop_timeout
    release.set()


def test_bad_options_are_refused():
    with pytest.raises(ValueError, match=">= 0"):
        Worker("w", lambda: True, min_interval=-1)
