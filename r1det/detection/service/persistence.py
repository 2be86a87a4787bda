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
from pathlib import Path
from typing import Any

from r1det.detection.online.detector import OnlineDetector
from r1det.detection.service.journal import AnnotationJournal, read_journal
from r1det.detection.service.refinement import RefinementSession
from r1det.detection.service.store import ModelStore

log = logging.getLogger(__name__)

LAST = "last"
#: the key of ``OnlineDetector.meta`` naming the last refinement round (journal) the model includes
ROUND_KEY = "journal_round"


def journal_path(store: ModelStore) -> Path:
    """The refinement round's annotation journal (one round at a time)."""
    return store.root / "journal" / "refinement.journal"


def new_journal(store: ModelStore) -> AnnotationJournal:
    return AnnotationJournal(journal_path(store))


def recover(detector: OnlineDetector, store: ModelStore, capacity: int) -> tuple[RefinementSession | None,
                                                                                dict[str, Any]]:
    """At start-up, after :func:`autoload`: the annotations of a round cut short by a kill, as a session to
    update the model with (None if there is nothing to recover), and what was found (for ``status``).

    A journal whose round the loaded model already includes (``meta[ROUND_KEY]``: killed after the save,
    before the journal was removed) is removed; one that is not a journal is renamed ``*.bad`` and reported.
    """
    path = journal_path(store)
    try:
        contents = read_journal(path)
    except FileNotFoundError:
        return None, {}
    except ValueError as e:
        bad = path.with_suffix(".bad")
        path.replace(bad)
        log.error("%s; kept as %s", e, bad)
        return None, {"error": f"{e}; kept as {bad}"}
    info: dict[str, Any] = {"round": contents.round_id, "annotations": len(contents.records),
                            "torn": contents.torn}
    if detector.meta.get(ROUND_KEY) == contents.round_id or not contents.records:
        path.unlink()
        return None, {**info, "applied": "already" if contents.records else "empty"}
    session = RefinementSession(capacity, AnnotationJournal(path, contents.round_id, resume=True), recovered=True)
    refused = [r.image_seq for r in contents.records
               if session.restore(r.image_seq, r.boxes, r.labels, r.image, r.annotator)]
    log.warning("recovered %d annotations of refinement round %s from %s (%d torn, %d refused); updating the "
                "model with them", len(contents.records), contents.round_id, path, contents.torn, len(refused))
    return session, {**info, "refused": len(refused), "applied": "now"}


def retire_round(session: RefinementSession) -> None:
    """After a refinement update (the caller saved the model): the round's journal is no longer needed."""
    if session.journal is not None:
        session.journal.remove()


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


def autosave(detector: OnlineDetector, store: ModelStore, with_dataset: bool,
             session: RefinementSession | None = None) -> None:
    """Save the model as ``last`` (and the dataset, if ``with_dataset``) after a change; after a refinement
    update (``session``), the model records the round it includes (see :func:`recover`)."""
    if session is not None and session.journal is not None:
        detector.meta[ROUND_KEY] = session.journal.round_id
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
