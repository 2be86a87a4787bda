"""Command-line tools: ``r1det sim catalog`` and ``r1det sim snapshot``."""
from __future__ import annotations

import argparse
import json
import sys

from .catalog import Catalog


def catalog_main(argv: list[str] | None = None) -> int:
    """``r1det sim catalog [--seed N] [--json]``: list every instance with category, split and group."""
    p = argparse.ArgumentParser(prog="r1det sim catalog", description="List the procedural object catalog.")
    p.add_argument("--seed", type=int, default=0, help="catalog seed (default 0)")
    p.add_argument("--json", action="store_true", help="print JSON (one list of objects) instead of a table")
    p.add_argument("--split", choices=("pretrain", "test"), help="only this split")
    a = p.parse_args(argv)
    cat = Catalog(a.seed)
    rows = [i for i in cat.instances if a.split is None or i.split == a.split]
    if a.json:
        json.dump([{"name": i.name, "category": i.category, "split": i.split, "group": i.group,
                    "pattern": i.pattern, "text": i.text, "style": i.style, "colors": i.colors,
                    "shape": dict(i.shape)} for i in rows], sys.stdout, indent=1)
        print()
        return 0
    print(f"{'name':<12} {'category':<9} {'split':<8} {'group':>5}  {'pattern':<8} text")
    for i in rows:
        print(f"{i.name:<12} {i.category:<9} {i.split:<8} {'-' if i.group is None else i.group:>5}  "
              f"{i.pattern:<8} {i.text}")
    print(f"# seed {a.seed}: {len(cat.pretrain)} pretrain, {len(cat.test)} test in groups "
          f"{[len(g) for g in cat.groups]}")
    return 0


def _parse_scene(text: str) -> tuple[str, list[str]]:
    parts = text.split(":")
    if parts[0] == "handheld" and len(parts) in (2, 3):
        return "handheld", parts[1:]
    if parts[0] == "table" and len(parts) == 3 and parts[2] in ("A", "B") and parts[1].isdigit():
        return "table", parts[1:]
    raise argparse.ArgumentTypeError(
        f"bad --scene {text!r}: expected handheld:<object>[:<motion>] or table:<group>:<A|B>")


def snapshot_main(argv: list[str] | None = None) -> int:
    """``r1det sim snapshot --scene handheld:<object>|table:<group>:<A|B> --out file.png``.

    Writes one PNG with both cameras' RGB and colour-mapped depth, ground-truth boxes drawn with labels.
    """
    p = argparse.ArgumentParser(prog="r1det sim snapshot", description="Render one annotated picture of a scene.")
    p.add_argument("--scene", required=True, type=_parse_scene,
                   help="handheld:<object>[:<motion>] or table:<group>:<A|B>")
    p.add_argument("--out", required=True, help="output PNG file")
    p.add_argument("--width", type=int, default=320)
    p.add_argument("--height", type=int, default=240)
    p.add_argument("--seed", type=int, default=0, help="scene seed")
    p.add_argument("--catalog-seed", type=int, default=0)
    p.add_argument("--time", type=float, default=0.0, help="seconds of simulation before the snapshot")
    p.add_argument("--shadows", action="store_true", help="render with shadows (slow; for comparison)")
    p.add_argument("--msaa", type=int, default=0, choices=(0, 2, 4, 8), help="MSAA samples (for comparison)")
    a = p.parse_args(argv)
    import cv2  # noqa: PLC0415  (heavy imports only once the arguments are fine)

    from .config import SimConfig  # noqa: PLC0415
    from .draw import snapshot_mosaic  # noqa: PLC0415
    from .simulator import Simulator  # noqa: PLC0415

    kind, args = a.scene
    cfg = SimConfig(width=a.width, height=a.height, catalog_seed=a.catalog_seed, shadows=a.shadows,
                    msaa_samples=a.msaa)
    with Simulator(cfg) as sim:
        try:
            if kind == "handheld":
                sim.scene_handheld(args[0], args[1] if len(args) > 1 else "mixed", seed=a.seed)
                title = f"hand-held: {args[0]} ({sim.scene.motion}), t = {a.time:.1f} s"
            else:
                sim.scene_table(int(args[0]), args[1], seed=a.seed)
                title = f"table-top: group {args[0]} arrangement {args[1]}: {', '.join(sim.scene.objects)}"
        except (KeyError, ValueError) as e:
            print(f"error: {e}", file=sys.stderr)
            return 2
        for _ in range(int(round(a.time * cfg.rate_hz))):
            sim.step()
        img = snapshot_mosaic(sim.render(("head", "torso")), title)
    if not cv2.imwrite(a.out, img[:, :, ::-1]):
        print(f"error: could not write {a.out}", file=sys.stderr)
        return 1
    print(f"wrote {a.out} ({img.shape[1]}x{img.shape[0]})")
    return 0


def shift_main(argv: list[str] | None = None) -> int:
    """``r1det sim shift [--group G] [--arrangement A|B] [--seed N] --out file.png``.

    One table scene's head view on the plain table, with each factor of the table's domain shift alone
    (the camera factor while the head turns, so its blur shows) and with all of them; ground-truth boxes
    drawn. docs/sim.md shows it.
    """
    p = argparse.ArgumentParser(prog="r1det sim shift",
                                description="Picture one table scene with each factor of its domain shift alone.")
    p.add_argument("--group", type=int, default=2, help="test group (default 2)")
    p.add_argument("--arrangement", choices=("A", "B"), default="A")
    p.add_argument("--seed", type=int, default=0, help="scene seed")
    p.add_argument("--out", required=True, help="output PNG file")
    a = p.parse_args(argv)
    import cv2  # noqa: PLC0415
    import numpy as np  # noqa: PLC0415

    from .config import SimConfig  # noqa: PLC0415
    from .draw import draw_boxes  # noqa: PLC0415
    from .shift import SHIFT_FACTORS  # noqa: PLC0415
    from .simulator import Simulator  # noqa: PLC0415

    panels = [("plain table", ())] + [(f"{f} only", (f,)) for f in SHIFT_FACTORS] + [("all factors", SHIFT_FACTORS)]
    tiles = []
    with Simulator(SimConfig(width=320, height=240)) as sim:
        for title, shift in panels:
            try:
                info = sim.scene_table(a.group, a.arrangement, seed=a.seed, shift=shift)
            except ValueError as e:
                print(f"error: {e}", file=sys.stderr)
                return 2
            if "camera" in shift:  # a turn of the head, caught mid-way: its sweep blurs the frame
                sim.set_joint_targets({"neck_yaw": 0.5})
                for _ in range(3):
                    sim.step()
            cam = sim.render(("head",)).cameras["head"]
            tile = draw_boxes(cam.rgb, cam.gt)
            note = f"{title}" + (f" (+{len(info.distractors)} distractors)" if info.distractors else "")
            cv2.rectangle(tile, (0, 0), (tile.shape[1], 16), (20, 20, 20), -1)
            cv2.putText(tile, note, (4, 12), cv2.FONT_HERSHEY_SIMPLEX, 0.4, (255, 255, 255), 1, cv2.LINE_AA)
            tiles.append(tile)
    tiles.append(np.zeros_like(tiles[0]))
    grid = np.vstack([np.hstack(tiles[i:i + 4]) for i in range(0, len(tiles), 4)])
    if not cv2.imwrite(a.out, grid[:, :, ::-1]):
        print(f"error: could not write {a.out}", file=sys.stderr)
        return 1
    print(f"wrote {a.out} ({grid.shape[1]}x{grid.shape[0]})")
    return 0
