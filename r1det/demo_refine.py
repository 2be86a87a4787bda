"""The second half of ``r1det demo``: the robot explores a table and refines its model with weak supervision.

After the supervised story (:mod:`r1det.demo`), the simulator shows the test group's table-top arrangement and
the teacher says "explore the table". The manager starts the detector's refinement, the selector, the
annotation tracker and the explorer; the selector self-labels the frames the detector is sure of and asks
about the others; the tracker answers what it can from the boxes it propagates and passes the rest to the
simulated teacher, pausing the exploration meanwhile. When the trajectory ends the manager has the detector
update its model.

The model is scored on the same views before (its guesses during the exploration, paired with the simulator's
ground truth by frame) and after (the explorer runs the trajectory again in inference): the mAP of each, and
what each part of the loop did, are printed and the per-class AP written as a PNG.
"""
from __future__ import annotations

import time
from pathlib import Path
from typing import Any

from r1det.bus import Bottle
from r1det.eval.annotation_sheet import AnnotationLog
from r1det.eval.live import LiveResult, LiveScore, describe


def rpc_status(client) -> dict[str, Any]:
    reply = client.request("status")
    return reply.json() if reply.ok else {}


def rpc_stats(client) -> dict[str, Any]:
    reply = client.request("stats")
    return reply.json() if reply.ok else {}


def wait_until(predicate, timeout: float, period: float = 0.5) -> bool:
    """Poll ``predicate()`` every ``period`` seconds until it is true (True) or ``timeout`` seconds pass (False)."""
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        if predicate():
            return True
        time.sleep(period)
    return False


def say(manager, sentence: str) -> str:
    print(f'  Teacher: "{sentence}"')
    reply = manager.call(sentence)
    print(f"  Robot:   {reply.removeprefix('ok ').removeprefix('fail ')}")
    return reply


def refinement_story(node, group: int, arrangement: str = "A", timeout: float = 180.0,
                     figure: Path | None = None, human: str = "teacher",
                     classes: list[str] | None = None) -> tuple[LiveResult, LiveResult] | None:
    """Explore ``group``'s table-top ``arrangement`` and refine; the (before, after) scores, or None if the
    refinement did not run to its end. Prints the story as it goes. ``human``: who answers the tracker's asks,
    the simulated ``teacher`` or a person on the web ``annotator``. ``classes``: the classes scored (default:
    every class the detector knows; ``r1det bench refinement --live`` scores a group on its own objects)."""
    clients = {name: node.rpc_client(port, timeout=30) for name, port in (
        ("sim", "/sim/rpc"), ("manager", "/manager/rpc"), ("detector", "/detection/rpc"),
        ("explorer", "/exploration/rpc"), ("selector", "/WSModule/rpc"), ("tracker", "/AnnotationsPropagator/rpc"),
        ("human", f"/{human}/rpc"), ("gaze", "/gaze/rpc"))}
    helper = "the simulated teacher draws the boxes" if human == "teacher" else "answer on the annotation page"
    speak = node.in_port("/demo/speak:i", Bottle, strict=True, connect=["/manager/speak:o"])
    before = LiveScore(node, "/demo/before", detections="/detection/refine/predictions:o")
    after = LiveScore(node, "/demo/after", detections="/detection/dets:o")
    annotations = AnnotationLog(node, "/demo/log", ["/WSModule/annotations:o", "/AnnotationsPropagator/annotations:o"])
    try:
        if classes is None:
            classes = rpc_status(clients["detector"]).get("classes", [])
        print(f"\n[refine] the group's objects are on the table (arrangement {arrangement}); the robot explores it")
        clients["sim"].call(f"scene table {group} {arrangement}")
        time.sleep(1.0)  # frames of the person's scene still on their way through the detector
        before.start()
        t0 = time.monotonic()
        if not say(clients["manager"], "explore the table").startswith("ok"):
            return None
        while speak.read(timeout=0) is not None:
            pass  # the reply just printed
        asks = 0

        def refining() -> bool:
            nonlocal asks
            while (said := speak.read(timeout=0)) is not None:
                text = " ".join(str(v) for v in said.values)
                asks += text.startswith("I am not sure")
                if asks <= 3 or not text.startswith("I am not sure"):
                    print(f"  Robot:   {text}" + (f"  ({helper})" if text.startswith("I am not sure") else ""))
            return rpc_status(clients["manager"]).get("state") == "inference"

        if not wait_until(refining, timeout):
            print(f"  (the refinement did not end within {timeout:g} s)")
            return None
        if asks > 3:
            print(f"  (the robot asked for help {asks} times in all)")
        took = time.monotonic() - t0
        scored_before = before.stop(classes)
        stats = {name: rpc_stats(clients[name]) for name in ("selector", "tracker", "human")}
        stats["detector"] = rpc_status(clients["detector"])
        last = stats["detector"].get("last_refinement") or {}
        print(f"  ({took:.0f} s: exploring, annotating and updating the model)")
        print("\n[refine] the model is scored again on the same views (the explorer repeats its trajectory)")
        clients["gaze"].call("stop")
        after.start()
        clients["explorer"].call("start")
        wait_until(lambda: rpc_status(clients["explorer"]).get("state") in ("finished", "failed", "idle"), timeout)
        scored_after = after.stop(classes)
        _report(stats, last, scored_before, scored_after)
        if figure is not None:
            from r1det.eval.figures import plot_map_table

            figure.parent.mkdir(parents=True, exist_ok=True)
            plot_map_table({"before refinement": scored_before.ap, "after refinement": scored_after.ap}, figure)
            print(f"  per-class AP before and after: {figure}")
            sheet = figure.with_name("refinement_annotations.png")
            if annotations.write_sheet(sheet):
                print(f"  annotated frames, boxes coloured by source (self blue, tracker orange, human green): {sheet}")
        return scored_before, scored_after
    finally:
        before.close()
        after.close()
        annotations.close()


def _report(stats: dict[str, dict], last: dict, before: LiveResult, after: LiveResult) -> None:
    sel, trk, hum = stats["selector"], stats["tracker"], stats["human"]
    print("\nRefinement summary")
    asked = sel.get("asked", {})
    why = ", ".join(f"{n} {c}" for c, n in asked.items() if n and c != "total")
    print(f"  selector: {sel.get('seen', '?')} frames scored by the detector, {sel.get('self_labelled', '?')} "
          f"self-labelled, {asked.get('total', '?')} asked ({why or 'none'}), {sel.get('skipped', '?')} skipped")
    causes = ", ".join(f"{n} {c}" for c, n in trk.get("by_cause", {}).items() if n)
    print(f"  tracker:  {trk.get('answered_by_tracker', '?')} asks answered from its tracks, "
          f"{trk.get('sent_to_human', '?')} sent to a human ({causes or 'none'})")
    if "queue" in hum:  # the web annotator
        q = hum["queue"]
        print(f"  annotator: {q.get('answered', '?')} images annotated on the page, {q.get('boxes', '?')} boxes, "
              f"{q.get('timed_out', '?')} unanswered")
    else:
        print(f"  teacher:  {hum.get('images_annotated', '?')} images annotated, "
              f"{hum.get('boxes_drawn', '?')} boxes drawn")
    by = last.get("by", {})
    print(f"  detector: {last.get('images', 0)} new images ({', '.join(f'{n} by {w}' for w, n in by.items())}), "
          f"model updated in {last.get('seconds', 0):.1f} s")
    print(f"  before refinement: {describe(before)}")
    print(f"  after refinement:  {describe(after)}")
