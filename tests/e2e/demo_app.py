"""Helpers of the end-to-end tests: the shipped demo application launched with per-module overrides."""
from __future__ import annotations

import dataclasses
from collections.abc import Iterator

import pytest

from r1det.launcher import Launcher, Manifest, load_manifest

#: Seconds allowed to learn one object (the detector's and the manager's ``train_timeout``, and the tests'
#: wait). A budget that only catches a hang, never a speed check (speed is ``r1det bench``'s): idle, an
#: object is learned in about 20 s; with other work on both cores the simulator renders 3-4 times slower,
#: and the 60 s default timed the teaching out once (150 frames at stride 3 are 450 rendered frames).
LEARN_BUDGET = 300.0
#: Seconds allowed for a stream to start flowing (first detections, a drawn image), on a loaded machine.
FLOW_BUDGET = 60.0
#: Seconds for one exploration (six views, each held until its frames are scored, at most 30 s each, and the
#: pauses while the teacher answers) and its update.
EXPLORE_BUDGET = 600.0
#: Seconds the launcher may take to start the application's processes.
START_BUDGET = 180.0

#: One selector threshold: an image is asked for below it and self-labelled above it. The exploration holds six
#: views, and the frames of one view score alike, so each view is asked or self-labelled mostly as a whole. The
#: value follows the image scores measured on the table this test explores (group 0, arrangement A, every
#: factor of the table shift on, two objects taught from 60 frames each): on the plain table they ran from 0.25
#: to 0.85 and 0.5 split them (5 runs asked 57-120 of 171-189 frames and self-labelled 69-114). With the shift
#: on (2026-12-23, the pre-training weights of that day) they run from 0 to 0.6, most below 0.3: with 0.5 a run
#: self-labelled none of 167 frames; with 0.25, two runs self-labelled 9 and 13 of 161-170 (too close to none);
#: with 0.2, three runs asked 133-143 of 167-170 frames, self-labelled 27-34, the tracker answered 130-140 asks
#: and the teacher 3, and the table's mAP went from 0.09-0.11 before to 0.72-0.75 after.
SPLIT = 0.2
#: The refinement tests' demo: 60 teaching frames per object (not the demo's 150, to keep the tests short)
#: and the selector's one threshold SPLIT.
REFINEMENT_SETTINGS = {
    "detection": {"train_frames": 60, "max_rate": 8.0, "train_timeout": LEARN_BUDGET},
    "manager": {"poll_period": 0.2, "train_timeout": LEARN_BUDGET},
    "WSModule": {"th_low": SPLIT, "th_high": SPLIT},
}


def hang_guard(objects: int, waits: float) -> pytest.MarkDecorator:
    """The pytest-timeout of an e2e test: its own budgets added up, ``objects`` objects learned (each within
    ``LEARN_BUDGET`` + 30 s) plus ``waits`` seconds of its other bounded waits, and the start.

    The suite's default timeout (300 s, pyproject.toml) guards unit tests; an e2e test whose every wait is
    bounded may legitimately take longer than that on a busy machine (two suites on these 2 cores took the
    three-object test past 300 s while each wait stayed within its budget), and a hang guard must not be
    the shortest budget of the test it guards."""
    return pytest.mark.timeout(objects * (LEARN_BUDGET + 30) + waits + START_BUDGET)


def status(client) -> dict:
    """A module's ``status`` reply as a dict."""
    return client.ask("status")


def overrides(manifest, **by_name):
    """``manifest`` with module ``name``'s config updated by ``by_name[name]`` (a dict of settings)."""
    mods = tuple(dataclasses.replace(m, config={**m.config, **by_name.get(m.name, {})}) for m in manifest.modules)
    return dataclasses.replace(manifest, modules=mods)


def launch_demo(bus, tmp_path, monkeypatch, manifest: Manifest | None = None, **by_name) -> Iterator[Launcher]:
    """Start the demo manifest (or ``manifest``; data under ``tmp_path``) with overrides; yield the launcher;
    stop it. Every module's output goes to ``tmp_path / "modules.log"``."""
    monkeypatch.setenv("R1DET_DATA", str(tmp_path / "data"))
    monkeypatch.setenv("MUJOCO_GL", "egl")
    log = open(tmp_path / "modules.log", "w", buffering=1)  # every module's output, kept for a failed test
    app = overrides(manifest or load_manifest("demo"), **by_name)
    launcher = Launcher(app, bus, out=log, start_timeout=START_BUDGET)
    try:
        launcher.start()
        yield launcher
    finally:
        launcher.stop()  # also when a module failed to start: no process is left behind
        log.close()
