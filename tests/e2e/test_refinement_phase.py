"""The refinement phase end to end, every part a real process of the demo application: teach two objects of a
group in hand, then "explore the table" with the group's objects on it and the simulated teacher as the human.
The selector self-labels some frames and asks about others, the tracker answers some asks and passes the rest
to the teacher (pausing the exploration meanwhile), the trajectory's end finishes the refinement, and the
updated model scores higher on the table's views than the model before (mAP over the table's four objects: the
two taught in hand, and the two the teacher's answers add as new classes)."""
from __future__ import annotations

import json
import time

import pytest

from r1det.bus import Bottle
from r1det.eval.live import LiveScore
from tests.e2e.demo_app import (
    EXPLORE_BUDGET,
    FLOW_BUDGET,
    LEARN_BUDGET,
    REFINEMENT_SETTINGS,
    hang_guard,
    launch_demo,
    status,
)
from tests.helpers import wait_until

GROUP = 0
#: Seconds for the second pass, in inference, after the exploration (EXPLORE_BUDGET)
SECOND_PASS_BUDGET = 300.0


@pytest.fixture
def app(bus, tmp_path, monkeypatch):
    yield from launch_demo(bus, tmp_path, monkeypatch, **REFINEMENT_SETTINGS)


def spoken(port) -> list[str]:
    out = []
    while (m := port.read(timeout=0)) is not None:
        out.append(" ".join(str(v) for v in m.values))
    return out


@hang_guard(objects=2, waits=FLOW_BUDGET + EXPLORE_BUDGET + SECOND_PASS_BUDGET + 10)
def test_explore_the_table_refines_the_model_with_self_labels_tracker_and_teacher(app, node):
    sim = node.rpc_client("/sim/rpc", timeout=30)
    manager = node.rpc_client("/manager/rpc", timeout=30)
    detector = node.rpc_client("/detection/rpc", timeout=30)
    clients = {name: node.rpc_client(f"/{name}/rpc", timeout=30)
               for name in ("exploration", "WSModule", "AnnotationsPropagator", "teacher", "gaze")}
    speak = node.in_port("/t/speak:i", Bottle, strict=True, connect=["/manager/speak:o"])
    control = node.in_port("/t/control:i", Bottle, strict=True, connect=["/AnnotationsPropagator/exploration:o"])
    catalog = [line.split() for line in sim.call("objects").splitlines()[1:]]
    objects = [words[0] for words in catalog if words[2:] == ["test", str(GROUP)]]
    taught = objects[:2]
    wait_until(lambda: manager.call("what is this") == "ok I don't know", FLOW_BUDGET, 0.5,
               what="detections reach the manager")
    for k, obj in enumerate(taught):
        assert sim.call(f"scene handheld {obj} mixed {k}").startswith("ok")
        time.sleep(0.5)  # the gaze finds the blob
        assert manager.call(f"have a look at this {obj.replace('_', ' ')}").startswith("ok")
        wait_until(lambda: status(manager)["state"] == "inference", LEARN_BUDGET + 30, 0.2, what=f"learning {obj}")
    assert status(detector)["classes"] == taught

    # the table: every object of the group, two of them known; the model's guesses while exploring are "before"
    assert sim.call(f"scene table {GROUP} A").startswith("ok")
    time.sleep(1.0)  # frames of the person's scene still on their way through the detector
    before = LiveScore(node, "/t/before", detections="/detection/refine/predictions:o")
    after = LiveScore(node, "/t/after", detections="/detection/dets:o")
    try:  # the scorers' threads stop even when an assertion fails
        before.start()
        spoken(speak)
        assert manager.call("explore the table") == "ok Ok, I am going to explore the table"
        said: list[str] = []
        wait_until(lambda: (said.extend(spoken(speak)), status(manager)["state"] == "inference")[1],
                   EXPLORE_BUDGET, 0.5, what="the exploration and the update to end")
        said += spoken(speak)
        scored_before = before.stop()  # every object on the table: the two not taught score 0

        sel = clients["WSModule"].ask("stats")
        trk = clients["AnnotationsPropagator"].ask("stats")
        tea = clients["teacher"].ask("stats")
        det = status(detector)
        # on failure, the whole loop's counts in full (a string message is not shortened by pytest)
        loop = json.dumps({"selector": sel, "tracker": trk, "teacher": tea, "explorer": status(clients["exploration"]),
                           "detector": det}, indent=1, default=str)
        assert sel["self_labelled"] > 0 and sel["asked"]["total"] > 0, loop
        assert trk["answered_by_tracker"] > 0 and trk["sent_to_human"] > 0, loop
        assert tea["images_annotated"] == trk["sent_to_human"], (tea, trk)  # it answered exactly what reached a human
        controls = [m.values[0] for m in iter(lambda: control.read(timeout=0), None)]
        assert "pause" in controls and "resume" in controls and controls.index("pause") < controls.index("resume")
        assert "I am not sure about what I see, can you help me?" in said
        last = det["last_refinement"]
        assert last["human"] == tea["images_annotated"], (last, tea)
        assert last["by"].get("self", 0) > 0 and last["by"].get("tracker", 0) > 0, last
        assert f"I updated my model with {last['images']} new images ({last['human']} from you)" in said, said
        assert det["state"] == "inference" and det["last_error"] == ""
        assert set(objects) <= set(det["classes"])  # the teacher's other objects became new classes

        # the same views again, in inference: the updated model scores higher on the table's objects
        clients["gaze"].call("stop")
        after.start()
        assert clients["exploration"].call("start").startswith("ok")
        wait_until(lambda: status(clients["exploration"])["state"] == "finished", SECOND_PASS_BUDGET, 0.5,
                   what="the second pass")
        scored_after = after.stop()
        assert scored_before.frames >= 20 and scored_after.frames >= 20, (scored_before, scored_after)
        assert scored_after.map > scored_before.map, (scored_before, scored_after)
    finally:
        before.close()
        after.close()
