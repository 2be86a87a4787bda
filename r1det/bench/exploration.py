"""``r1det bench exploration``: what the head camera sees at each step of the explorer's trajectory.

For every test group's arrangements A and B, the explorer (:class:`r1det.refinement.exploration.Explorer`)
walks the trajectory on the in-process simulator: one command per simulated frame (30 frames/s of
simulated time, the module's rate), the joints read back each frame, and the detector's scoring stood in
for by one scored frame every ``1 / scored_rate`` simulated seconds (``--scored-rate``, default 6: what the
detector scores in the demo on 2 idle cores), so a view is held as the module holds it. Per step it
reports the simulated seconds to reach the pose (within the file's tolerance) and, at the middle of the
dwell, how many of the group's objects have a ground-truth box in the head camera (and how many of those
lie wholly inside the image, not cut by its border). ``--sheet`` writes a contact sheet of the head view
at each step for one group.
"""
from __future__ import annotations

import argparse
import json
from typing import Any

_IN_FRAME_MARGIN_PX = 0.5


def walk(sim, explorer, group: int, arrangement: str, max_s: float = 300.0, scored_rate: float = 6.0) -> dict[str, Any]:
    """Run ``explorer`` from the table scene's start pose to the end on ``sim``; ``scored_rate``: frames the
    detector scores a second (simulated), fed to :meth:`~r1det.refinement.exploration.Explorer.on_scored`.

    Returns:
        {"reach_s": [seconds per step], "visible": [objects with a box per step], "in_frame": [...],
        "objects": n, "duration_s": start to finished, "state": final state, "reason": failure reason,
        "views": [head rgb uint8 [H, W, 3] with its boxes, per step]}.
    """
    from r1det.drawing import draw_labelled_boxes

    info = sim.scene_table(group, arrangement)
    objects = set(info.objects)
    n = len(explorer.trajectory.steps)
    visible: list[int] = [0] * n
    in_frame: list[int] = [0] * n
    views: list[Any] = [None] * n
    rendered = [False] * n
    rate = sim.config.rate_hz
    t0 = float(sim.data.time)
    explorer.start(0.0)
    frames = 0
    next_scored = 0.0
    while explorer.state not in ("finished", "failed") and frames < max_s * rate:
        now = float(sim.data.time) - t0
        if scored_rate > 0 and now >= next_scored:
            explorer.on_scored()
            next_scored += 1.0 / scored_rate
        out = explorer.on_joints(sim.joints(), now)
        if out.head or out.torso:
            sim.set_joint_targets({**out.head, **out.torso})
        st = explorer.status(now)
        i = st["step"] - 1
        if (st["state"] == "holding" and not rendered[i]
                and st["phase_s"] >= explorer.trajectory.steps[i].dwell / 2):
            cam = sim.render(("head",)).cameras["head"]
            gt = [g for g in cam.gt if g.label in objects]
            h, w = cam.rgb.shape[:2]
            m = _IN_FRAME_MARGIN_PX
            visible[i] = len(gt)
            in_frame[i] = sum(1 for g in gt if g.box[0] > m and g.box[1] > m and g.box[2] < w - m and g.box[3] < h - m)
            views[i] = draw_labelled_boxes(cam.rgb, [g.box for g in gt], [g.label for g in gt])
            rendered[i] = True
        sim.step()
        frames += 1
    return {"group": group, "arrangement": arrangement, "objects": len(objects),
            "reach_s": list(explorer.reach_s), "visible": visible, "in_frame": in_frame,
            "duration_s": explorer.duration_s, "state": explorer.state, "reason": explorer.reason, "views": views}


def contact_sheet(rows: list[dict[str, Any]], names: list[str]):
    """One row of captioned head views per walked scene: uint8 [R * (H + 22), n * W, 3]."""
    import numpy as np

    from r1det.drawing import caption_bar

    lines = []
    for r in rows:
        tiles = []
        for i, (name, view) in enumerate(zip(names, r["views"])):
            img = view if view is not None else np.zeros_like(next(v for v in r["views"] if v is not None))
            tiles.append(caption_bar(img, f"group {r['group']}{r['arrangement']} step {i + 1} {name}: "
                                          f"{r['visible'][i]}/{r['objects']} objects"))
        lines.append(np.concatenate(tiles, 1))
    return np.concatenate(lines, 0)


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="r1det bench exploration", description=__doc__.splitlines()[0])
    p.add_argument("--trajectory", default="", help="trajectory file (default: the shipped sim/exploration.toml)")
    p.add_argument("--groups", default="", help="comma-separated test groups (default: all)")
    p.add_argument("--sheet", metavar="PNG", help="write a contact sheet of the head view at each step")
    p.add_argument("--sheet-group", type=int, default=0, help="the group of the contact sheet (A and B rows)")
    p.add_argument("--scored-rate", type=float, default=6.0,
                   help="frames the detector scores a second, simulated (default 6; 0: none)")
    p.add_argument("--json", metavar="FILE", help="write the results as JSON")
    a = p.parse_args(argv)

    from r1det.refinement.exploration import Explorer, load_trajectory  # noqa: PLC0415
    from r1det.sim import Simulator  # noqa: PLC0415

    traj = load_trajectory(a.trajectory or None)
    names = [s.name for s in traj.steps]
    with Simulator() as sim:
        groups = [int(g) for g in a.groups.split(",")] if a.groups else list(range(len(sim.catalog.groups)))
        rows = [walk(sim, Explorer(traj), g, arr, scored_rate=a.scored_rate) for g in groups for arr in "AB"]
    print(f"r1det bench exploration: {traj.source}, {len(names)} steps, tolerance "
          f"{traj.tolerance * 57.29578:.2g} deg / {traj.tolerance_m:g} m, dwell {traj.dwell_s:g} s in all, "
          f"{traj.frames} scored frames a view at {a.scored_rate:g} frames/s")
    print("per step: objects with a ground-truth box in the head camera at mid-dwell / of them wholly inside "
          "the image; reach = simulated s from the previous pose")
    print(f"{'scene':<6} " + " ".join(f"{n[:11]:>11}" for n in names) + f" {'total s':>8}")
    for r in rows:
        cells = [f"{v}/{f} {t:.2f}s" if k < len(r["reach_s"]) else "-"
                 for k, (v, f, t) in enumerate(zip(r["visible"], r["in_frame"], r["reach_s"] + [0.0] * len(names)))]
        total = "-" if r["duration_s"] is None else f"{r['duration_s']:.2f}"
        print(f"{r['group']}{r['arrangement']:<5} " + " ".join(f"{c:>11}" for c in cells) + f" {total:>8}"
              + ("" if r["state"] == "finished" else f"  {r['state']}: {r['reason']}"))
    if a.sheet:
        import cv2  # noqa: PLC0415

        sheet = contact_sheet([r for r in rows if r["group"] == a.sheet_group], names)
        cv2.imwrite(a.sheet, cv2.cvtColor(sheet, cv2.COLOR_RGB2BGR), [cv2.IMWRITE_PNG_COMPRESSION, 9])
        print(f"wrote {a.sheet}")
    if a.json:
        with open(a.json, "w") as f:
            json.dump({"trajectory": traj.source, "steps": names,
                       "results": [{k: v for k, v in r.items() if k != "views"} for r in rows]}, f, indent=1)
        print(f"wrote {a.json}")
    return 0 if all(r["state"] == "finished" for r in rows) else 1


if __name__ == "__main__":
    raise SystemExit(main())
