"""``r1det bench refinement --live``: Table I of the protocol over the real processes and bus.

The demo's manifest (``ports/demo.toml``: router, simulator, blobber, gaze, detector, manager, explorer,
selector, tracker, simulated teacher), its sim started with the run's seed as scene and catalog seed. The
supervised phase is the demo's, on all 21 test objects: the simulator shows each in hand and the manager is
told "have a look at this <object>". The model then is saved (``save model`` / ``save dataset``) and put
back before each group, so every group starts from the same model before refinement, as in the in-process
run. Per group, the demo's refinement story (:func:`r1det.demo_refine.refinement_story`): "explore the
table" on arrangement A, scored on the group's objects while exploring (before) and on a second pass of the
trajectory after the update (after).

Unlike the in-process run the detector scores what the machine lets it (fewer frames when busy) and the
after-model is scored on a second tour rather than on the same frames, so the two agree within noise, not
to the digit.
"""
from __future__ import annotations

import dataclasses
import sys
import time
from typing import Any

from r1det.launcher import Launcher, Manifest, load_manifest

__all__ = ["BEFORE", "agreement", "run_live", "with_seed"]

#: The names the saved model before refinement gets in the detector's store.
BEFORE = "bench_before"


def with_seed(manifest: Manifest, seed: int) -> Manifest:
    """``manifest`` with its sim module's scene and catalog seed set to ``seed``."""
    modules = tuple(dataclasses.replace(m, config={**m.config, "seed": seed, "catalog_seed": seed})
                    if m.kind == "sim" else m for m in manifest.modules)
    if not any(m.kind == "sim" for m in manifest.modules):
        raise ValueError(f"manifest {manifest.name}: no sim module")
    return dataclasses.replace(manifest, modules=modules)


def run_live(seeds: tuple[int, ...], groups: tuple[int, ...], learn_timeout: float = 120.0,
             manifest: str = "demo") -> dict[str, Any]:
    """Table I over the bus; returns {seed: {"learned": n, "groups": {g: {"before_A", "after_A", ...}}}}."""
    from r1det.bus.config import load_bus_config
    from r1det.demo_refine import refinement_story, rpc_status, wait_until

    out: dict[str, Any] = {}
    for seed in seeds:
        launcher = Launcher(with_seed(load_manifest(manifest), seed), load_bus_config())
        try:
            launcher.start()
            node = launcher.node
            assert node is not None
            sim, manager, detector = (node.rpc_client(p, timeout=30) for p in ("/sim/rpc", "/manager/rpc",
                                                                                "/detection/rpc"))
            rows = [line.split() for line in sim.call("objects").splitlines()[1:]]
            test = [(r[0], int(r[3])) for r in rows if len(r) >= 4 and r[2] == "test"]
            manager.call("forget all objects")
            learned = 0
            for k, (obj, _) in enumerate(test):
                sim.call(f"scene handheld {obj} mixed {k}")
                time.sleep(0.5)  # the gaze finds the blob
                if manager.call(f"have a look at this {obj.replace('_', ' ')}").startswith("ok"):
                    wait_until(lambda m=manager: rpc_status(m).get("state") == "inference", learn_timeout)
                    learned += obj in rpc_status(detector).get("classes", [])
                print(f"  seed {seed}: taught {obj} ({learned}/{k + 1} learned)", file=sys.stderr)
            for what in ("model", "dataset"):
                reply = detector.call(f"save {what} {BEFORE}")
                if not reply.startswith("ok"):
                    raise RuntimeError(f"save {what}: {reply}")
            per: dict[str, Any] = {}
            for g in groups:
                for what in ("dataset", "model"):  # the dataset first: loading it retrains every class
                    reply = detector.call(f"load {what} {BEFORE}")
                    if not reply.startswith("ok"):
                        raise RuntimeError(f"load {what}: {reply}")
                    wait_until(lambda d=detector: rpc_status(d).get("state") == "inference", 300.0)
                names = [o for o, grp in test if grp == g]
                scores = refinement_story(node, g, "A", timeout=learn_timeout * 3, classes=names)
                if scores is None:
                    per[str(g)] = {"error": "the refinement did not run to its end"}
                    continue
                before, after = scores
                per[str(g)] = {"objects": names, "before_A": before.map, "after_A": after.map,
                               "frames_before": before.frames, "frames_after": after.frames,
                               "last_refinement": rpc_status(detector).get("last_refinement")}
            out[str(seed)] = {"learned": learned, "objects": len(test), "groups": per}
        finally:
            launcher.stop()
    return out


def agreement(live: dict[str, Any], in_process: dict[str, Any]) -> list[dict[str, Any]]:
    """Per seed and group: Table I live beside in-process (``run``'s "seeds"), and the differences.

    The live detections come over the bus from the detector module, above its threshold: they are compared
    with the in-process mAP at the threshold (``*_at_threshold``; a JSON from before the ranking has that
    mAP alone, as ``before_A`` and ``after_A``)."""
    rows = []
    for seed, s in live.items():
        for g, r in s["groups"].items():
            ref = in_process.get(seed, {}).get("groups", {}).get(g)
            if ref is None or "error" in r:
                continue
            before = ref.get("before_A_at_threshold", ref["before_A"])
            after = ref["weak"].get("after_A_at_threshold", ref["weak"]["after_A"])
            rows.append({"seed": seed, "group": g, "before_live": r["before_A"], "before": before,
                         "after_live": r["after_A"], "after": after,
                         "d_before": r["before_A"] - before, "d_after": r["after_A"] - after})
    return rows


