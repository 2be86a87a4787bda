"""The detector's files: the ``last`` model (and dataset) reloaded at start and saved after each change,
and ``save`` / ``load`` of named models and datasets in the :class:`~r1det.detection.service.store.ModelStore`.

Every function here takes the detector unlocked: the caller holds the service's detector lock.
"""
from __future__ import annotations

import logging

from r1det.detection.online.detector import OnlineDetector
from r1det.detection.service.store import ModelStore

log = logging.getLogger(__name__)

LAST = "last"


def autoload(detector: OnlineDetector, store: ModelStore) -> str:
    """Reload the last saved dataset and model; returns "" or why it could not."""
    last = store.last()
    try:
        if "dataset" in last:
            detector.load_dataset(store.path("dataset", last["dataset"]))
        if "model" in last:
            detector.load_model(store.path("model", last["model"]))
            log.info("reloaded model %s: %s", last["model"], detector.classes)
    except (ValueError, FileNotFoundError) as e:
        error = f"could not reload the last model: {e}"
        log.warning("%s", error)
        return error
    return ""


def autosave(detector: OnlineDetector, store: ModelStore, with_dataset: bool) -> None:
    """Save the model as ``last`` (and the dataset, if ``with_dataset``) after a change."""
    detector.save_model(store.path("model", LAST))
    store.set_last("model", LAST)
    if with_dataset:
        detector.save_dataset(store.path("dataset", LAST))
        store.set_last("dataset", LAST)


def save(detector: OnlineDetector, store: ModelStore, kind: str, name: str) -> str:
    """``save model|dataset <name>``: the reply."""
    try:
        path = store.path(kind, name)
        (detector.save_model if kind == "model" else detector.save_dataset)(path)
        store.set_last(kind, name)
    except FileNotFoundError:
        return f"fail no {kind} named {name!r}; saved: {', '.join(store.names(kind)) or 'none'}"
    except ValueError as e:
        return f"fail {e}"
    return f"ok saved {kind} {name} ({path})"


def load(detector: OnlineDetector, store: ModelStore, kind: str, name: str) -> str | None:
    """``load model|dataset <name>``: None if loaded, else the ``fail`` reply (the dataset's classes
    are not retrained here: the caller starts that job)."""
    try:
        path = store.path(kind, name)
        if kind == "model":
            detector.load_model(path)
            store.set_last(kind, name)
        else:
            detector.load_dataset(path)
    except FileNotFoundError:
        return f"fail no {kind} named {name!r}; saved: {', '.join(store.names(kind)) or 'none'}"
    except ValueError as e:
        return f"fail {e}"
    return None


def listing(store: ModelStore) -> str:
    """``list models``: the reply."""
    return (f"ok models: {', '.join(store.names('model')) or 'none'}; "
            f"datasets: {', '.join(store.names('dataset')) or 'none'}")
