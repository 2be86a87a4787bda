"""``r1det bench sim [--json FILE]``: frames per second of full head frames (RGB + depth + ground truth)."""
from __future__ import annotations

import argparse
import json
import os
import platform
import time


def _measure(sim, frames: int, step: bool, repeats: int = 3) -> tuple[float, float]:
    """Frames per second of ``render(("head",))`` (after ``step()`` when ``step``).

    The frames are timed in ``repeats`` chunks; returns (best chunk, median chunk) so that a burst of
    load from other processes on a shared machine shows as a gap between the two.
    """
    for _ in range(5):
        sim.render(("head",))
    rates = []
    chunk = max(1, frames // repeats)
    for _ in range(repeats):
        t0 = time.perf_counter()
        for _ in range(chunk):
            if step:
                sim.step()
            sim.render(("head",))
        rates.append(chunk / (time.perf_counter() - t0))
    rates.sort()
    return rates[-1], rates[len(rates) // 2]


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="r1det bench sim", description=__doc__)
    p.add_argument("--frames", type=int, default=200, help="frames per measurement (default 200)")
    p.add_argument("--sizes", default="320x240,640x480", help="comma-separated WxH list")
    p.add_argument("--looks", action="store_true",
                   help="also measure 320x240 with shadows and with 4x MSAA (what turning them off saves)")
    p.add_argument("--json", metavar="FILE", help="write the results as JSON")
    a = p.parse_args(argv)
    if a.frames < 1:
        p.error("--frames must be >= 1")
    from tqdm import tqdm  # noqa: PLC0415

    from r1det.sim.config import SimConfig  # noqa: PLC0415
    from r1det.sim.simulator import Simulator  # noqa: PLC0415

    sizes = []
    for s in a.sizes.split(","):
        try:
            w, h = (int(v) for v in s.lower().split("x"))
        except ValueError:
            p.error(f"bad size {s!r}: expected WxH, e.g. 320x240")
        sizes.append((w, h, False, 0))
    if a.looks:
        sizes += [(320, 240, True, 0), (320, 240, False, 4)]
    load_before = os.getloadavg()
    rows = []
    catalog = None
    for w, h, shadows, msaa in tqdm(sizes, desc="bench sim", unit="config"):
        t0 = time.perf_counter()
        sim = Simulator(SimConfig(width=w, height=h, shadows=shadows, msaa_samples=msaa), catalog=catalog)
        build_s = time.perf_counter() - t0
        catalog = sim.catalog
        test = catalog.test[0].name
        for scenario in ("handheld", "table"):
            t0 = time.perf_counter()
            n_switch = 20
            for k in range(n_switch):
                if scenario == "handheld":
                    sim.scene_handheld(catalog.instances[k].name, "mixed", seed=k)
                else:
                    sim.scene_table(k % 5, "AB"[k % 2])
            switch_ms = (time.perf_counter() - t0) / n_switch * 1000
            if scenario == "handheld":
                sim.scene_handheld(test, "mixed")
            else:
                sim.scene_table(4, "A")
            best, median = _measure(sim, a.frames, step=False)
            best_s, median_s = _measure(sim, a.frames, step=True)
            rows.append({
                "scenario": scenario, "width": w, "height": h, "shadows": shadows, "msaa": msaa,
                "fps_render": best, "fps_render_median": median,
                "fps_step_render": best_s, "fps_step_render_median": median_s,
                "scene_switch_ms": switch_ms, "build_s": build_s,
            })
        sim.close()
    load_after = os.getloadavg()
    print(f"r1det sim benchmark: full head frame = RGB + depth + ground-truth boxes; {a.frames} frames each")
    print(f"machine: {platform.processor() or platform.machine()}, {os.cpu_count()} CPUs, "
          f"load average (1 min) before {load_before[0]:.2f} / after {load_after[0]:.2f}")
    print("fps = best / median of 3 chunks; 'step+render' adds one physics + teacher step per frame")
    print(f"{'scenario':<9} {'size':>8} {'shadows':>7} {'msaa':>4} {'render fps':>13} {'step+render fps':>15} "
          f"{'switch ms':>9} {'build s':>7}")
    for r in rows:
        print(f"{r['scenario']:<9} {r['width']:>4}x{r['height']:<3} {str(r['shadows']):>7} {r['msaa']:>4} "
              f"{r['fps_render']:>6.1f}/{r['fps_render_median']:<6.1f} "
              f"{r['fps_step_render']:>7.1f}/{r['fps_step_render_median']:<7.1f} "
              f"{r['scene_switch_ms']:>9.2f} {r['build_s']:>7.2f}")
    if a.json:
        with open(a.json, "w") as f:
            json.dump({"frames": a.frames, "cpus": os.cpu_count(), "loadavg_before": load_before,
                       "loadavg_after": load_after, "results": rows}, f, indent=1)
        print(f"wrote {a.json}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
