"""``r1det bench soak``: the whole application streaming for minutes, watched for leaks, slow-downs and stalls.

Starts the demo manifest (a local router if none runs, the simulator, the blobber, the gaze, the detector,
the manager, the explorer, the selector, the tracker and the teacher) as separate processes, teaches the
detector one object (the first of test group 0, from the blobber's boxes as in the demo), then leaves the
simulator streaming its head camera at its rate (30 frames/s) with that object in the teacher's hand and the
detector scoring, for ``--minutes``. Every ``--sample`` seconds it records, per process, the resident memory
(RSS, psutil) and the CPU used; the frames per second the simulator published and the detector scored (from
their ``status``); and the latency of every detection message that arrives here: the time from the frame's
stamp (taken when the simulator published it) to its detections reaching another process. The launcher
watches the modules throughout (a dead one would be restarted and counted).

After ``--warmup`` minutes (imports, the first model, caches) it checks:

* memory: per process, the median RSS of the last ``span`` against that of the first ``span`` after the
  warm-up (``span``: a minute, at most a third of the measured time): growth at most ``--max-growth`` (5 %);
* throughput: the simulator's and the detector's frames per second in the last ``span`` at least
  ``1 - --max-fall`` (90 %) of the first ``span``'s;
* latency: the p99 over the measured time at most ``--max-p99`` seconds, and no window without detections;
* no module restarted.

Prints a table, writes JSON and a PNG (RSS per process, frames per second and latency against time).
Exit code 0 when every check passes, 1 otherwise.
"""
from __future__ import annotations

import argparse
import json
import os
import platform
import sys
import tempfile
import threading
import time
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import numpy as np


@dataclass(frozen=True)
class SoakConfig:
    """Soak settings.

    Attributes:
        minutes: minutes of streaming measured (after the object is learned), warm-up included.
        warmup: minutes at the start left out of the checks.
        sample: seconds between two samples.
        group: test group whose first object is taught.
        train_frames: frames the detector collects to learn it (None: the manifest's, 150).
        learn_timeout: seconds allowed to learn it.
        max_growth: largest RSS growth of any process (fraction) between the first and the last ``span``.
        max_fall: largest fall in frames per second (fraction) between the first and the last ``span``.
        max_p99: largest p99 latency (seconds) from a frame's stamp to its detections arriving here.
    """

    minutes: float = 10.0
    warmup: float = 1.0
    sample: float = 5.0
    group: int = 0
    train_frames: int | None = None
    learn_timeout: float = 300.0
    max_growth: float = 0.05
    max_fall: float = 0.10
    max_p99: float = 1.0

    def __post_init__(self) -> None:
        if not 0 <= self.warmup < self.minutes:
            raise ValueError(f"warmup ({self.warmup} min) must be at least 0 and less than minutes ({self.minutes})")
        if self.sample <= 0 or self.sample * 3 > (self.minutes - self.warmup) * 60:
            raise ValueError(f"sample ({self.sample} s) must be positive and fit 3 times in the measured time")


class LatencyProbe:
    """Receives ``/detection/dets:o`` on its own port and keeps, per window, the seconds from each message's
    stamp (the frame's publication, ``time.time()`` in the simulator) to its arrival here."""

    def __init__(self, node) -> None:
        from r1det.bus import Detections

        self._lock = threading.Lock()
        self._lat: list[float] = []
        self.port = node.in_port("/soak/dets:i", Detections, connect=["/detection/dets:o"], callback=self._on)

    def _on(self, msg) -> None:
        now = time.time()
        with self._lock:
            self._lat.append(now - msg.stamp)

    def take(self) -> list[float]:
        """The latencies (seconds) received since the last call."""
        with self._lock:
            out, self._lat = self._lat, []
        return out


def _rss_cpu(procs: dict[str, Any], pids: dict[str, int]) -> tuple[dict[str, float], dict[str, float]]:
    """RSS (MiB) and CPU seconds (user + system) of each process in ``pids``; ``procs`` caches psutil handles."""
    import psutil

    rss, cpu = {}, {}
    for name, pid in pids.items():
        p = procs.get(name)
        if p is None or p.pid != pid:
            p = procs[name] = psutil.Process(pid)
        try:
            with p.oneshot():
                rss[name] = p.memory_info().rss / 2**20
                t = p.cpu_times()
                cpu[name] = t.user + t.system
        except psutil.NoSuchProcess:
            continue
    return rss, cpu


def summarise(samples: list[dict[str, Any]], cfg: SoakConfig) -> dict[str, Any]:
    """The checks over ``samples`` (as :func:`run` records them: ``t`` seconds since streaming began, ``rss``
    MiB per process, ``sim_fps``, ``det_fps``, ``lat`` the window's latencies in seconds, ``restarts``)."""
    warm = cfg.warmup * 60
    measured = [s for s in samples if s["t"] > warm]
    if len(measured) < 3:
        raise ValueError(f"{len(measured)} samples after the warm-up; need 3")
    length = measured[-1]["t"] - warm
    span = min(60.0, length / 3)
    first = [s for s in measured if s["t"] <= warm + span]
    last = [s for s in measured if s["t"] >= measured[-1]["t"] - span]
    procs = sorted(set().union(*(s["rss"] for s in measured)))
    memory = {}
    for name in procs:
        a = float(np.median([s["rss"][name] for s in first if name in s["rss"]]))
        b = float(np.median([s["rss"][name] for s in last if name in s["rss"]]))
        memory[name] = {"first_mib": round(a, 1), "last_mib": round(b, 1), "growth": round(b / a - 1, 4)}
    total_a = sum(m["first_mib"] for m in memory.values())
    total_b = sum(m["last_mib"] for m in memory.values())
    fps = {}
    for key in ("sim_fps", "det_fps"):
        a, b = float(np.mean([s[key] for s in first])), float(np.mean([s[key] for s in last]))
        fps[key] = {"first": round(a, 2), "last": round(b, 2), "fall": round(1 - b / a, 4) if a > 0 else 1.0}
    lat = np.concatenate([np.asarray(s["lat"], float) for s in measured]) if measured else np.zeros(0)
    empty = sum(1 for s in measured if not s["lat"])
    p50, p99 = (float(np.percentile(lat, q)) for q in (50, 99)) if len(lat) else (float("nan"),) * 2
    restarts = measured[-1]["restarts"]
    checks = {
        "memory": max(m["growth"] for m in memory.values()) <= cfg.max_growth,
        "throughput": all(f["fall"] <= cfg.max_fall for f in fps.values()),
        "latency": bool(len(lat)) and p99 <= cfg.max_p99 and empty == 0,
        "no_restart": sum(restarts.values()) == 0,
    }
    return {"span_s": round(span, 1), "measured_s": round(length, 1), "memory": memory,
            "memory_total": {"first_mib": round(total_a, 1), "last_mib": round(total_b, 1),
                             "growth": round(total_b / total_a - 1, 4)},
            "fps": fps, "latency": {"n": int(len(lat)), "p50_s": round(p50, 4), "p99_s": round(p99, 4),
                                    "max_s": round(float(lat.max()), 4) if len(lat) else None,
                                    "windows_without": empty},
            "restarts": restarts, "checks": checks, "passed": all(checks.values())}


def _teach(node, cfg: SoakConfig, say) -> str:
    """Teach the first object of ``cfg.group`` as the demo does; return its name. RuntimeError if not learned."""
    sim = node.rpc_client("/sim/rpc", timeout=30)
    manager = node.rpc_client("/manager/rpc", timeout=30)
    detector = node.rpc_client("/detection/rpc", timeout=30)
    objects = [line.split()[0] for line in sim.call("objects").splitlines()[1:]
               if line.split()[2:] == ["test", str(cfg.group)]]
    if not objects:
        raise ValueError(f"test group {cfg.group} has no objects")
    obj = objects[0]
    spoken = obj.replace("_", " ")
    if cfg.train_frames is not None:
        reply = detector.call(f"set train_frames {cfg.train_frames}")
        if not reply.startswith("ok"):
            raise RuntimeError(f"the detector refused train_frames {cfg.train_frames}: {reply}")
    manager.call("forget all objects")
    sim.call(f"scene handheld {obj} mixed 0")
    time.sleep(0.5)  # the head turns towards the object
    t0 = time.monotonic()
    say(f"teaching the {spoken}: {manager.call(f'have a look at this {spoken}')}")
    while manager.ask("status")["state"] != "inference":
        if time.monotonic() - t0 > cfg.learn_timeout:
            raise RuntimeError(f"the {spoken} was not learned in {cfg.learn_timeout:.0f} s")
        time.sleep(0.2)
    last = manager.ask("status").get("last_reply", "")
    if not last.startswith("ok"):
        raise RuntimeError(f"the {spoken} was not learned: {last}")
    say(f"learned in {time.monotonic() - t0:.1f} s: {last}")
    return obj


def run(cfg: SoakConfig, bus=None, log=None, progress: bool = True) -> dict[str, Any]:
    """Start the demo application, teach one object, stream for ``cfg.minutes`` and sample; see the module doc.

    Args:
        bus: a :class:`~r1det.bus.config.BusConfig` (None: :func:`~r1det.bus.config.load_bus_config`).
        log: where the modules' output goes (None: a file in a temporary folder).

    Returns:
        {"config", "object", "samples": [per sample: t, rss {process: MiB}, cpu {process: CPU fraction of one
        core over the window}, sim_fps, det_fps, lat [s], restarts {module: n}], "summary" (see
        :func:`summarise})}.
    """
    from tqdm import tqdm

    from r1det.bus.config import load_bus_config
    from r1det.launcher import Launcher, load_manifest

    tmp = tempfile.TemporaryDirectory(prefix="r1det-soak-")
    old_data = os.environ.get("R1DET_DATA")
    os.environ["R1DET_DATA"] = str(Path(tmp.name) / "data")  # the modules inherit it: no user model is touched
    out = log if log is not None else open(Path(tmp.name) / "modules.log", "w", buffering=1)
    launcher = Launcher(load_manifest("demo"), bus if bus is not None else load_bus_config(), out=out)
    samples: list[dict[str, Any]] = []
    try:
        launcher.start()
        node = launcher.node
        assert node is not None  # start() joined the bus
        obj = _teach(node, cfg, lambda text: print(f"[soak] {text}", flush=True))
        sim = node.rpc_client("/sim/rpc", timeout=30)
        detector = node.rpc_client("/detection/rpc", timeout=30)
        assert sim.call(f"scene handheld {obj} rotation3d 1").startswith("ok")
        probe = LatencyProbe(node)
        procs: dict[str, Any] = {}

        def pids() -> dict[str, int]:
            out = {c.spec.name: c.proc.pid for c in launcher.children if c.proc is not None}
            if launcher.router is not None:
                out["router"] = launcher.router.pid
            out["bench"] = os.getpid()  # this process: the launcher, the latency probe
            return out

        def counters() -> tuple[float, int, int]:
            return time.monotonic(), sim.ask("status")["frames"], detector.ask("status")["frames_scored"]

        total = cfg.minutes * 60
        t_start, frames0, scored0 = counters()
        probe.take()
        _, cpu0 = _rss_cpu(procs, pids())
        bar = tqdm(total=round(total), desc="soak", unit="s", disable=not progress)
        while True:
            time.sleep(max(0.0, t_start + (len(samples) + 1) * cfg.sample - time.monotonic()))
            launcher.watch_once()  # restart a dead module, as `r1det run` does
            t, frames, scored = counters()
            rss, cpu = _rss_cpu(procs, pids())
            prev = samples[-1] if samples else {"t": 0.0}
            dt = (t - t_start) - prev["t"]
            samples.append({
                "t": round(t - t_start, 2), "rss": {k: round(v, 1) for k, v in rss.items()},
                "cpu": {k: round((cpu[k] - cpu0.get(k, cpu[k])) / dt, 3) for k in cpu},
                "sim_fps": round((frames - frames0) / dt, 2), "det_fps": round((scored - scored0) / dt, 2),
                "lat": [round(x, 4) for x in probe.take()],
                "restarts": {c.spec.name: c.restarts for c in launcher.children}})
            frames0, scored0, cpu0 = frames, scored, cpu
            bar.update(round(t - t_start) - bar.n)
            last = samples[-1]
            bar.set_postfix_str(f"sim {last['sim_fps']:.1f} fps, detector {last['det_fps']:.1f} fps, "
                                f"RSS {sum(rss.values()):.0f} MiB")
            if t - t_start >= total:
                break
        bar.close()
    finally:
        launcher.stop()
        if log is None:
            out.close()
        if old_data is None:
            os.environ.pop("R1DET_DATA", None)
        else:
            os.environ["R1DET_DATA"] = old_data
        tmp.cleanup()
    return {"config": asdict(cfg), "object": obj, "samples": samples, "summary": summarise(samples, cfg)}


def plot(res: dict[str, Any], path: str | Path) -> None:
    """RSS per process, frames per second and latency (p50, p99 per window) against minutes, warm-up shaded."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    s = res["samples"]
    t = np.array([x["t"] for x in s]) / 60
    warm = res["config"]["warmup"]
    fig, ax = plt.subplots(3, 1, figsize=(9, 10), sharex=True)
    memory = res["summary"]["memory"]  # growth against each process's first span after the warm-up
    for name in sorted(memory, key=lambda n: -memory[n]["first_mib"]):
        ref = memory[name]["first_mib"]
        ax[0].plot(t, [100 * (x["rss"][name] / ref - 1) if name in x["rss"] else np.nan for x in s],
                   label=f"{name} ({ref:.0f} MiB)")
    limit = 100 * res["config"]["max_growth"]
    ax[0].axhline(limit, color="red", ls="--", lw=0.8, label=f"limit +{limit:g} %")
    ax[0].set_ylabel("resident memory, change (%)")
    ax[0].set_ylim(min(-1.0, ax[0].get_ylim()[0]), max(limit * 1.2, ax[0].get_ylim()[1]))
    ax[0].legend(fontsize=7, ncol=3)
    ax[1].plot(t, [x["sim_fps"] for x in s], label="simulator published")
    ax[1].plot(t, [x["det_fps"] for x in s], label="detector scored")
    ax[1].set_ylabel("frames / s")
    ax[1].set_ylim(bottom=0)
    ax[1].legend(fontsize=8)
    for q, style in ((50, "-"), (99, "--")):
        ax[2].plot(t, [np.percentile(x["lat"], q) * 1000 if x["lat"] else np.nan for x in s], style,
                   label=f"p{q} per window")
    ax[2].set_ylabel("frame to detections (ms)")
    ax[2].set_xlabel("minutes of streaming")
    ax[2].legend(fontsize=8)
    for a in ax:
        a.axvspan(0, warm, color="0.9", zorder=0)
        a.grid(alpha=0.3)
    sm = res["summary"]
    ax[0].set_title(f"r1det soak: {res['config']['minutes']:g} min, warm-up {warm:g} min shaded; max RSS growth "
                    f"{100 * max(m['growth'] for m in sm['memory'].values()):+.1f} %, p99 "
                    f"{1000 * sm['latency']['p99_s']:.0f} ms, {'PASS' if sm['passed'] else 'FAIL'}", fontsize=9)
    fig.tight_layout()
    tmp = Path(path).with_suffix(".tmp.png")
    fig.savefig(tmp, dpi=110)
    plt.close(fig)
    os.replace(tmp, path)


def format_report(res: dict[str, Any]) -> str:
    sm, cfg = res["summary"], res["config"]
    lines = [f"r1det soak: the demo application, the {res['object']} learned, streaming {sm['measured_s']:.0f} s "
             f"after a {cfg['warmup']:g}-minute warm-up; first and last {sm['span_s']:.0f} s compared", "",
             "| process | RSS first (MiB) | RSS last (MiB) | growth |", "|---|---|---|---|"]
    for name, m in sorted(sm["memory"].items(), key=lambda kv: -kv[1]["first_mib"]):
        lines.append(f"| {name} | {m['first_mib']:.1f} | {m['last_mib']:.1f} | {100 * m['growth']:+.2f} % |")
    mt = sm["memory_total"]
    lines.append(f"| all | {mt['first_mib']:.1f} | {mt['last_mib']:.1f} | {100 * mt['growth']:+.2f} % |")
    f, la = sm["fps"], sm["latency"]
    lines += ["", f"simulator {f['sim_fps']['first']:.1f} -> {f['sim_fps']['last']:.1f} frames/s, detector "
              f"{f['det_fps']['first']:.1f} -> {f['det_fps']['last']:.1f} scored/s; latency frame to detections "
              f"p50 {1000 * la['p50_s']:.0f} ms, p99 {1000 * la['p99_s']:.0f} ms, max "
              f"{1000 * (la['max_s'] or 0):.0f} ms over {la['n']} messages ({la['windows_without']} windows without); "
              f"restarts {sum(sm['restarts'].values())}",
              "checks: " + ", ".join(f"{k} {'ok' if v else 'FAILED'}" for k, v in sm["checks"].items())
              + f" (growth <= {100 * cfg['max_growth']:g} %, fall <= {100 * cfg['max_fall']:g} %, "
              f"p99 <= {cfg['max_p99']:g} s)"]
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="r1det bench soak", description=__doc__.split("\n\n")[0])
    d = SoakConfig()
    p.add_argument("--minutes", type=float, default=d.minutes, help=f"minutes streamed (default {d.minutes:g})")
    p.add_argument("--warmup", type=float, default=d.warmup, help=f"minutes left out of the checks ({d.warmup:g})")
    p.add_argument("--sample", type=float, default=d.sample, help=f"seconds between samples ({d.sample:g})")
    p.add_argument("--train-frames", type=int, help="frames to learn the object (default: the manifest's)")
    p.add_argument("--max-growth", type=float, default=d.max_growth, help="largest RSS growth (fraction)")
    p.add_argument("--max-fall", type=float, default=d.max_fall, help="largest fall in frames/s (fraction)")
    p.add_argument("--max-p99", type=float, default=d.max_p99, help="largest p99 latency (seconds)")
    p.add_argument("--json", metavar="FILE", default="soak.json", help="results (default soak.json)")
    p.add_argument("--png", metavar="FILE", default="soak.png", help="the figure (default soak.png; '' for none)")
    a = p.parse_args(argv)
    try:
        cfg = SoakConfig(minutes=a.minutes, warmup=a.warmup, sample=a.sample, train_frames=a.train_frames,
                         max_growth=a.max_growth, max_fall=a.max_fall, max_p99=a.max_p99)
    except ValueError as e:
        p.error(str(e))
    load_before = os.getloadavg()
    try:
        res = run(cfg)
    except (RuntimeError, ValueError) as e:
        print(f"error: {e}", file=sys.stderr)
        return 1
    res["loadavg_before"], res["loadavg_after"] = load_before, os.getloadavg()
    res["machine"] = f"{platform.processor() or platform.machine()}, {os.cpu_count()} CPUs"
    print(f"machine: {res['machine']}; load average {load_before[0]:.2f} -> {res['loadavg_after'][0]:.2f}")
    print(format_report(res))
    if a.json:
        tmp = Path(a.json).with_suffix(".tmp")
        tmp.write_text(json.dumps(res, indent=1))
        os.replace(tmp, a.json)
        print(f"wrote {a.json}")
    if a.png:
        plot(res, a.png)
        print(f"wrote {a.png}")
    return 0 if res["summary"]["passed"] else 1
