"""Process set-up (r1det.process): the MuJoCo GL default, and the import order that avoids the triton crash.

The crash needs a fresh process (it happens while a shared library loads), so those tests run Python in a
subprocess.
"""
from __future__ import annotations

import os
import signal
import subprocess
import sys
import textwrap

import pytest

from r1det.process import gl_backend, prepare_process, triton_library
from tests.helpers import ROOT


def run_python(code: str, timeout: float = 240.0) -> subprocess.CompletedProcess:
    env = dict(os.environ, PYTHONPATH=str(ROOT), MUJOCO_GL="egl")
    return subprocess.run([sys.executable, "-c", textwrap.dedent(code)], env=env, cwd=ROOT, capture_output=True,
                          text=True, timeout=timeout)


def test_mujoco_gl_defaults_to_egl_and_a_choice_is_kept(monkeypatch):
    monkeypatch.delenv("MUJOCO_GL", raising=False)
    assert prepare_process() == "egl" and os.environ["MUJOCO_GL"] == "egl"
    monkeypatch.setenv("MUJOCO_GL", " OSMesa ")
    assert gl_backend() == "osmesa" and os.environ["MUJOCO_GL"] == " OSMesa "


def test_a_simulator_then_the_detector_feature_extractor_in_one_process():
    """The order that crashed: render with the simulator (EGL starts Mesa), then load the detector."""
    proc = run_python("""
        from r1det.process import prepare_process, triton_library
        prepare_process()                       # what r1det.cli.main does first
        from r1det.sim import SimConfig, Simulator
        lib = triton_library()
        assert lib is None or str(lib) in open("/proc/self/maps").read(), "triton not loaded before the GL context"
        with Simulator(SimConfig(width=320, height=240)) as sim:
            sim.scene_handheld(sim.catalog.test[0].name)
            rgb = sim.render(("head",)).cameras["head"].rgb
            from r1det.detection.offline.extractor import FeatureExtractor   # imports torchvision.ops: triton
            extractor = FeatureExtractor.from_weights(None)
            (proposals, features), = extractor.extract([rgb])
            sim.step()
            assert sim.render(("head",)).cameras["head"].rgb.shape == (240, 320, 3)   # still renders
        print("proposals", len(proposals), "features", tuple(features.shape))
    """)
    assert proc.returncode == 0, (proc.returncode, proc.stderr[-3000:])
    words = proc.stdout.split()
    assert words[0] == "proposals" and int(words[1]) > 0 and words[3] == f"({words[1]},", proc.stdout


@pytest.mark.skipif(triton_library() is None, reason="triton is not installed: nothing to crash")
def test_without_the_preload_importing_triton_after_a_render_crashes():
    """The control: the crash is real here, so the test above tests the fix (skipped where the GL
    driver brings no LLVM of its own, e.g. a GPU driver's EGL)."""
    proc = run_python("""
        import r1det.process
        r1det.process.preload_triton = lambda: False   # what the fix does, undone
        from r1det.process import loaded_llvm
        from r1det.sim import SimConfig, Simulator
        sim = Simulator(SimConfig(width=64, height=48))
        sim.render(("head",))
        print("llvm", loaded_llvm(), flush=True)
        import triton
        print("imported triton")
    """)
    if "llvm None" in proc.stdout:
        pytest.skip("this OpenGL driver loads no LLVM: the crash cannot happen here")
    assert proc.returncode == -signal.SIGSEGV, (proc.returncode, proc.stdout, proc.stderr[-2000:])
    assert "imported triton" not in proc.stdout
