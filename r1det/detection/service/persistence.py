"""The detector's files: the ``last`` model (and dataset) reloaded at start and saved after each change,
and ``save`` / ``load`` of named models and datasets in the :class:`~r1det.detection.service.store.ModelStore`.

Every function here takes the detector unlocked: the caller holds the service's detector lock.

A damaged file never stops the detector: at start, a ``last.json``, ``last`` model or dataset that cannot
be read is logged (a warning naming the file and what is wrong, also the status's ``last_error``) and the
detector starts without it (the model and the dataset are reloaded independently, so a damaged dataset
does not lose a good model); it does not crash-loop under a launcher that restarts it. The next save
replaces the damaged file. ``load`` of a damaged file replies ``fail <file>: <what is wrong>`` and keeps
the model (or dataset) the detector had; ``save`` on a full disk replies ``fail ... No space left on
device: '<file>'`` and the previous file stays as it was.
"""
from __future__ import annotations

import logging

from r1det.detection.online.detector import OnlineDetector
from r1det.detection.service.store import ModelStore

log = logging.getLogger(__name__)

LAST = "last"


def autoload(detector: OnlineDetector, store: ModelStore) -> str:
    """Reload the last saved dataset and model; returns "" or why one could not be (also logged)."""
    for stale in store.remove_stale_temporaries():
        log.info("removed %s, left by a save that did not finish", stale)
    try:
        last = store.last()
    except ValueError as e:
        error = f"could not reload the last model: {e}; starting without a model"
        log.warning("%s", error)
        return error
    errors = []
    for kind in ("dataset", "model"):
        if kind not in last:
            continue
        try:
            path = store.path(kind, last[kind])
            (detector.load_dataset if kind == "dataset" else detector.load_model)(path)
        except (ValueError, OSError) as e:
            errors.append(f"could not reload the last {kind}: {e}; starting without it")
            log.warning("%s", errors[-1])
        else:
            log.info("reloaded %s %s: %s", kind, last[kind],
                     detector.classes if kind == "model" else f"{len(detector.dataset)} frames")
    return "; ".join(errors)


def autosave(detector: OnlineDetector, store: ModelStore, with_dataset: bool) -> None:
    """Save the model as ``last`` (and the dataset, if ``with_dataset``) after a change."""
    detector.save_model(store.path("model", LAST))
    store.set_last("model", LAST)
    if with_dataset:
        detector.save_dataset(store.path("dataset", LAST))
        store.set_last("dataset", LAST)


def save(detector: OnlineDetector, store: ModelStore, kind: str, name: str) -> str:
    """``save model|dataset <name>``: the reply (a failed write, e.g. a full disk, keeps the previous file)."""
    try:
        path = store.path(kind, name)
        (detector.save_model if kind == "model" else detector.save_dataset)(path)
        store.set_last(kind, name)
    except ValueError as e:
        return f"fail {e}"
    except OSError as e:
        return f"fail could not save {kind} {name}: {e}"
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
    except (ValueError, OSError) as e:  # a damaged file (FileError) names itself
        return f"fail {e}"
    return None


def listing(store: ModelStore) -> str:
    """``list models``: the reply."""
    return (f"ok models: {', '.join(store.names('model')) or 'none'}; "
            f"datasets: {', '.join(store.names('dataset')) or 'none'}")
