"""The detector's commands as words: their help, and :func:`parse`, which checks a command's form (usage,
label, file name) and names the trigger of ``fsm/detector.toml`` it fires. What a command does, and in
which states it may, is the service's and the state file's business.
"""
from __future__ import annotations

import re
from dataclasses import dataclass
from typing import Any

from r1det.detection.service.store import check_name

#: The ``help`` of the detector's commands.
HELP = {
    "train <label>": "collect frames with the blob's box and learn <label> (replaces it if known)",
    "cancel": "stop learning: the frames collected so far are dropped, the class is not trained",
    "forget <label>": "forget one class",
    "forget all": "forget every class and the whole dataset",
    "start refinement": "offer each frame for annotation and keep the annotations",
    "stop refinement": "add the annotations to the dataset and retrain the classes they touch",
    "save model <name>": "save classifiers and refiners as <name>",
    "load model <name>": "load a saved model",
    "save dataset <name>": "save the stored training data as <name>",
    "load dataset <name>": "load saved training data and retrain every class from it",
    "list classes": "the known classes",
    "list models": "saved models and datasets",
}  # settings (set <param> <value>) are the module runtime's: r1det.module, DetectorModule.SETTINGS

_LABEL = re.compile(r"^[A-Za-z0-9][A-Za-z0-9_.-]{0,63}$")


def valid_label(label: object) -> bool:
    """True for a class name the detector takes: 1-64 letters, digits, '_', '.' or '-', first a letter or digit."""
    return isinstance(label, str) and _LABEL.fullmatch(label) is not None


@dataclass(frozen=True)
class DetectorCommand:
    """A well-formed command: ``event`` (a trigger of ``fsm/detector.toml``) and its words.

    args: train (label), forget (label), save (kind, name), load_model / load_dataset (name),
    list ("classes" or "models"); none for the others.
    """

    event: str
    args: tuple[str, ...] = ()


def parse(words: list[Any]) -> DetectorCommand | str | None:
    """The command in ``words``; a ``fail ...`` reply if its form is wrong; None if it is not the detector's."""
    w = [str(x) for x in words]
    head = w[0]
    if head == "train":
        if len(w) != 2:
            return "fail usage: train <label>"
        if not valid_label(w[1]):
            return f"fail invalid label {w[1]!r}: use 1-64 letters, digits, '_', '.' or '-'"
        return DetectorCommand("train", (w[1],))
    if head == "forget":
        if len(w) != 2:
            return "fail usage: forget <label> | forget all"
        return DetectorCommand("forget_all") if w[1] == "all" else DetectorCommand("forget", (w[1],))
    if head == "cancel":
        return DetectorCommand("cancel") if len(w) == 1 else "fail usage: cancel (no arguments)"
    if w[:2] in (["start", "refinement"], ["stop", "refinement"]):
        if len(w) == 2:
            return DetectorCommand(f"{w[0]}_refinement")
        return "fail usage: start refinement | stop refinement"
    if head in ("save", "load"):
        if len(w) != 3 or w[1] not in ("model", "dataset"):
            return f"fail usage: {head} model <name> | {head} dataset <name>"
        try:
            check_name(w[2])
        except ValueError as e:
            return f"fail {e}"
        return DetectorCommand("save", (w[1], w[2])) if head == "save" else DetectorCommand(f"load_{w[1]}", (w[2],))
    if head == "list":
        if w[1:] in (["classes"], ["models"]):
            return DetectorCommand("list", (w[1],))
        return "fail usage: list classes | list models"
    return None
