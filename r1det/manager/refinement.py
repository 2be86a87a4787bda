"""The manager's side of the refinement phase, as pure functions: the events of ``/manager/refine:i``, the
detector's reply to ``stop refinement``, and when the update it starts is over.

The protocol the refinement modules share, as the manager sees it:

- ``/manager/refine:i`` receives Bottles from the tracker, ``["pause", <cause>]`` (it sent an ask to a
  human) and ``["resume"]``, and from the explorer ``["step", i, n, name]`` (step i of n reached, 1-based),
  ``["finished", n]`` (the trajectory ended) and ``["failed", "<why>"]``, and from the web annotator
  ``["unanswered", <request_id>, "<sentence>"]`` (nobody answered a request on the page in time).
- The detector answers ``stop refinement`` with ``ok updating the model with N annotated frames`` (a job
  started) or ``ok refinement stopped: no annotated frames, the model is unchanged``; its ``status`` then
  reports ``"state": "refine"`` until the job is over, then ``"inference"`` with ``last_refinement``
  (``{"images": N, "by": {"self": a, "tracker": b, "human:alice": c, ...}, "refused": r, "seconds": t}``,
  optionally ``"round"``, a counter of finished updates) and ``last_error`` ("" unless the job failed).

The race: a status reply may still show the state before the stop for a moment. The update is over only
when the detector reports ``inference`` *and* its ``last_refinement`` is newer than the one it reported
before the stop (a larger ``round`` when both carry it, otherwise a different value), or its
``last_error`` changed to a non-empty text. A detector whose status has no ``last_refinement`` at all (an
older one) is done at its first ``inference``.
"""
from __future__ import annotations

import re
from dataclasses import dataclass
from numbers import Integral
from typing import Any

#: annotators whose images are the robot's own (self-labels, the tracker's propagated boxes); every
#: other annotator ("teacher", "human:<name>") counts as "from you"
ROBOT_ANNOTATORS = ("self", "tracker")

_FRAMES = re.compile(r"with (\d+) annotated")


@dataclass(frozen=True)
class RefineEvent:
    """One message of ``/manager/refine:i``.

    Attributes:
        kind: "pause", "resume", "step", "finished", "failed" or "unanswered".
        text: the pause's cause, the failure's reason or the annotator's sentence ("" otherwise).
        step, steps: for "step": step i of n (1-based); for "finished": steps = n.
        name: the step's name; for "unanswered", the request id.
    """

    kind: str
    text: str = ""
    step: int = 0
    steps: int = 0
    name: str = ""


def _count(v: Any, what: str) -> int:
    if not isinstance(v, Integral) or isinstance(v, bool) or int(v) < 0:
        raise ValueError(f"{what} must be an integer >= 0, got {v!r}")
    return int(v)


def parse_refine_event(values: list[Any]) -> RefineEvent:
    """The event of a Bottle's values (see the module docstring).

    Raises:
        ValueError: an unknown kind or values that do not fit it (the module drops and counts it).
    """
    if not values or not isinstance(values[0], str):
        raise ValueError(f"expected a kind word first, got {values[:1]!r}")
    kind, rest = values[0], values[1:]
    if kind == "resume" and not rest:
        return RefineEvent("resume")
    if kind in ("pause", "failed") and rest:
        return RefineEvent(kind, " ".join(str(v) for v in rest))
    if kind == "unanswered" and len(rest) >= 2:
        return RefineEvent("unanswered", " ".join(str(v) for v in rest[1:]), name=str(rest[0]))
    if kind == "finished" and len(rest) == 1:
        return RefineEvent("finished", steps=_count(rest[0], "finished n"))
    if kind == "step" and len(rest) == 3:
        i, n = _count(rest[0], "step i"), _count(rest[1], "step n")
        if not 1 <= i <= n:
            raise ValueError(f"step {i} of {n}: expected 1 <= i <= n")
        return RefineEvent("step", step=i, steps=n, name=str(rest[2]))
    raise ValueError(f"not a refinement event: {values!r}; expected [pause, cause], [resume], "
                     "[step, i, n, name], [finished, n], [failed, why] or [unanswered, request_id, sentence]")


def stop_reply_frames(text: str) -> int | None:
    """Annotated frames the update takes, from the text after ``ok`` of the reply to ``stop refinement``:
    N of "updating the model with N annotated frames", 0 for "no annotated frames", None if not said."""
    if "no annotated frames" in text:
        return 0
    m = _FRAMES.search(text)
    return int(m.group(1)) if m else None


def human_images(by: Any) -> int | None:
    """Images annotated by people (every annotator but :data:`ROBOT_ANNOTATORS`) from ``last_refinement``'s
    ``by``; None when ``by`` is not a map of annotator -> count."""
    if not isinstance(by, dict):
        return None
    try:
        return sum(_count(v, f"by[{k!r}]") for k, v in by.items() if k not in ROBOT_ANNOTATORS)
    except ValueError:
        return None


def newer(last: Any, before: Any) -> bool:
    """Whether the detector's ``last_refinement`` ``last`` is a later one than ``before`` (see the race in
    the module docstring)."""
    if not isinstance(last, dict):
        return False
    if not isinstance(before, dict):
        return True
    if isinstance(last.get("round"), Integral) and isinstance(before.get("round"), Integral):
        return int(last["round"]) > int(before["round"])
    return last != before


@dataclass(frozen=True)
class UpdateWait:
    """What the manager waits for after ``stop refinement``.

    Attributes:
        expect: the detector started an update job (False: nothing to add, or it refused the stop).
        frames: annotated frames the detector said it adds (None: not said).
        before: ``last_refinement`` reported before the stop (None: none or not known).
        error_before: ``last_error`` reported before the stop.
        why: why there is no update ("" when there is one, or nothing was gathered).
    """

    expect: bool
    frames: int | None = None
    before: Any = None
    error_before: str = ""
    why: str = ""


@dataclass(frozen=True)
class Outcome:
    """How the update ended: kind "updated" (images, human; human None when not known), "unchanged"
    (nothing was gathered), "failed" (why)."""

    kind: str
    images: int = 0
    human: int | None = None
    why: str = ""


def update_outcome(wait: UpdateWait, info: dict[str, Any]) -> Outcome | None:
    """The outcome once the detector's status ``info`` shows the update over; None: keep waiting."""
    if info.get("state") != "inference":
        return None
    if not wait.expect:
        return Outcome("failed", why=wait.why) if wait.why else Outcome("unchanged")
    error = str(info.get("last_error") or "")
    if error and error != wait.error_before:
        return Outcome("failed", why=error)
    if "last_refinement" not in info:  # an older detector: it says nothing more than the state
        return Outcome("updated", images=wait.frames or 0)
    last = info["last_refinement"]
    if not newer(last, wait.before):
        return None  # the status of before the stop, or the job not written yet
    images = last.get("images")
    n = int(images) if isinstance(images, Integral) and not isinstance(images, bool) else (wait.frames or 0)
    return Outcome("updated" if n else "unchanged", images=n, human=human_images(last.get("by")))
