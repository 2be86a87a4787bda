"""The soak benchmark in short form (issue 14): the demo application as real processes, one object learned,
90 s of streaming with the detector scoring; every process sampled throughout, frames and detections in every
window, no restart. The 10-minute run with its growth, fall and p99 checks is ``r1det bench soak``
(docs/reliability.md, "Soak")."""
from __future__ import annotations

import math

from r1det.bench.soak import SoakConfig, plot, run
from tests.e2e.demo_app import START_BUDGET, hang_guard

MODULES = {"sim", "blobber", "gaze", "detection", "manager", "exploration", "WSModule", "AnnotationsPropagator",
           "teacher"}


@hang_guard(objects=1, waits=90 + 60)
def test_the_application_streams_for_90_seconds_with_every_process_sampled(bus, tmp_path, monkeypatch):
    monkeypatch.setenv("MUJOCO_GL", "egl")
    cfg = SoakConfig(minutes=1.5, warmup=0.5, sample=5, train_frames=40, learn_timeout=START_BUDGET)
    with open(tmp_path / "modules.log", "w", buffering=1) as log:
        res = run(cfg, bus=bus, log=log, progress=False)
    samples, sm = res["samples"], res["summary"]
    assert len(samples) == 18 and samples[-1]["t"] >= 90
    for s in samples:
        assert MODULES | {"bench"} <= set(s["rss"]), s["rss"].keys()
        assert all(v > 10 for v in s["rss"].values()), s["rss"]
        assert s["sim_fps"] > 0 and s["det_fps"] > 0, s  # the camera streams and the detector scores throughout
        assert s["lat"] and all(0 <= x < 60 for x in s["lat"]), s["lat"][:10]
        assert sum(s["restarts"].values()) == 0, s["restarts"]
    assert sm["checks"]["no_restart"] and sm["latency"]["windows_without"] == 0
    assert all(math.isfinite(m["growth"]) for m in sm["memory"].values())
    plot(res, tmp_path / "soak.png")
    assert (tmp_path / "soak.png").stat().st_size > 10_000
