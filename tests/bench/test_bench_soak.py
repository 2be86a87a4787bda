"""The soak benchmark's checks on made-up samples (no processes): what counts as growth, a fall, a stall."""
from __future__ import annotations

import pytest

from r1det.bench.soak import SoakConfig, format_report, plot, summarise

CFG = SoakConfig(minutes=4, warmup=1, sample=5)


def samples(rss=lambda t: 100.0, sim=lambda t: 30.0, det=lambda t: 8.0, lat=lambda t: [0.1, 0.2], restarts=0):
    """A sample every 5 s for 4 minutes, two processes ("a" follows ``rss``, "b" stays at 50 MiB)."""
    return [{"t": float(t), "rss": {"a": rss(t), "b": 50.0}, "cpu": {"a": 0.5, "b": 0.1}, "sim_fps": sim(t),
             "det_fps": det(t), "lat": lat(t), "restarts": {"a": restarts, "b": 0}} for t in range(5, 245, 5)]


def test_a_steady_application_passes():
    sm = summarise(samples(), CFG)
    assert sm["passed"] and sm["span_s"] == 60.0 and sm["measured_s"] == 180.0
    assert sm["memory"]["a"] == {"first_mib": 100.0, "last_mib": 100.0, "growth": 0.0}
    assert sm["fps"]["sim_fps"] == {"first": 30.0, "last": 30.0, "fall": 0.0}
    assert sm["latency"]["n"] == 2 * 36 and sm["latency"]["p50_s"] == pytest.approx(0.15)


def test_memory_growing_after_the_warm_up_fails_but_growth_during_it_does_not():
    assert not summarise(samples(rss=lambda t: 100.0 + 0.05 * t), CFG)["checks"]["memory"]  # +9 % in 3 min
    assert summarise(samples(rss=lambda t: 40.0 + t if t <= 60 else 100.0), CFG)["checks"]["memory"]


def test_a_fall_in_frames_per_second_fails():
    sm = summarise(samples(det=lambda t: 8.0 if t < 180 else 6.0), CFG)
    assert not sm["checks"]["throughput"] and sm["fps"]["det_fps"]["fall"] == pytest.approx(0.25)
    assert sm["checks"]["memory"] and sm["checks"]["latency"]


def test_slow_detections_or_a_window_without_any_fail_the_latency_check():
    assert not summarise(samples(lat=lambda t: [0.1] * 98 + [2.0, 2.0]), CFG)["checks"]["latency"]
    sm = summarise(samples(lat=lambda t: [] if t == 150 else [0.1]), CFG)
    assert not sm["checks"]["latency"] and sm["latency"]["windows_without"] == 1


def test_a_restart_fails_and_the_report_and_figure_say_so(tmp_path):
    res = {"config": {**CFG.__dict__}, "object": "mug_1", "samples": samples(restarts=1)}
    res["summary"] = summarise(res["samples"], CFG)
    assert not res["summary"]["passed"] and res["summary"]["checks"]["no_restart"] is False
    assert "no_restart FAILED" in format_report(res)
    plot(res, tmp_path / "soak.png")
    assert (tmp_path / "soak.png").stat().st_size > 10_000


def test_settings_that_leave_no_measured_time_are_refused():
    with pytest.raises(ValueError, match="warmup"):
        SoakConfig(minutes=1, warmup=1)
    with pytest.raises(ValueError, match="sample"):
        SoakConfig(minutes=1, warmup=0.9, sample=5)
