"""Process set-up that must happen before any library starts: the one place that does it.

:func:`prepare_process` is called first by the ``r1det`` entry point (:func:`r1det.cli.main`) and by
:mod:`r1det.sim` when it is imported (for scripts and tests that use the simulator without the CLI). It
is idempotent and cheap (about 40 ms, 3 MB of private memory). It does two things:

1. **MuJoCo's OpenGL backend.** ``MUJOCO_GL`` defaults to ``egl``: headless machines need EGL (or
   OSMesa), and MuJoCo would pick GLFW, which needs a display. MuJoCo reads the variable when it is
   first imported; :func:`gl_backend` keeps the choice so the renderer uses it even when ``mujoco`` was
   imported before.

2. **Load triton's native library before any OpenGL context exists.** On a machine without a GPU
   driver, EGL renders with Mesa's llvmpipe, which loads the system's LLVM (``libLLVM-15.so.1`` here,
   pulled in by ``swrast_dri.so`` when the simulator creates its context). ``triton`` (installed with
   torch, imported by ``torchvision.ops`` through ``torch._dynamo``) ships ``libtriton.so`` with its own,
   newer LLVM linked in statically and its LLVM symbols exported unversioned. Loaded *after* Mesa's LLVM,
   the dynamic linker binds about 12,000 of libtriton's ``llvm::`` references to the LLVM 15 definitions
   already in the process (``LD_DEBUG=bindings`` shows e.g. ``llvm::DebugCounter::instance()`` bound
   to ``libLLVM-15.so.1``): libtriton's static initialisers then run LLVM 15 code on objects laid out for
   its own LLVM and the process dies with SIGSEGV in ``free()`` (from ``_GLOBAL__sub_I_PassBuilder.cpp``)
   while importing ``triton``, i.e. at ``import torchvision.ops``. Loaded *before*, libtriton binds to its
   own copy and Mesa's LLVM, loaded later, to itself (its symbols are versioned ``@LLVM_15``); both work,
   and the renders are bit-identical. So a process that builds a simulator and then loads the detector
   (benchmarks, tests, notebooks) crashed unless torch came first; importing torch itself does not load
   triton. Loading only the shared library (``ctypes.CDLL``), not the ``triton`` package, keeps the
   cost small for the many processes that never use torch. Reproduce: render with
   ``r1det.sim.Simulator`` with :func:`preload_triton` disabled, then ``import triton``.
"""
from __future__ import annotations

import ctypes
import importlib.util
import logging
import os
from pathlib import Path

log = logging.getLogger(__name__)

_prepared = False


def gl_backend() -> str:
    """MuJoCo's OpenGL backend: ``$MUJOCO_GL`` lower-cased, set to ``egl`` when unset."""
    return os.environ.setdefault("MUJOCO_GL", "egl").strip().lower()


def triton_library() -> Path | None:
    """Path of triton's native library (``triton/_C/libtriton*.so``), or None without triton.

    Finds the package without importing it.
    """
    spec = importlib.util.find_spec("triton")
    if spec is None or not spec.submodule_search_locations:
        return None
    for folder in spec.submodule_search_locations:
        found = sorted(Path(folder, "_C").glob("libtriton*.so"))
        if found:
            return found[0]
    return None


def loaded_llvm() -> str | None:
    """Path of a system LLVM library already mapped into this process (Linux), or None."""
    try:
        with open("/proc/self/maps") as f:
            for line in f:
                if "/libLLVM" in line:
                    return line.split(maxsplit=5)[-1].strip()
    except OSError:
        pass
    return None


def preload_triton() -> bool:
    """Load triton's native library now, before an OpenGL context loads Mesa's LLVM (module docstring).

    Returns:
        True when it was loaded (or already was), False when triton is not installed, cannot load, or
        when an LLVM library is already in the process (loading it then is what crashes).
    """
    path = triton_library()
    if path is None:
        return False
    llvm = loaded_llvm()
    if llvm is not None:
        log.warning("%s is already loaded (an OpenGL context exists): importing torchvision or triton "
                    "in this process may crash; call r1det.process.prepare_process() first", llvm)
        return False
    try:
        ctypes.CDLL(str(path))
    except OSError as e:  # a broken triton: torch would fail on it later with its own message
        log.debug("could not preload %s: %s", path, e)
        return False
    return True


def prepare_process() -> str:
    """Set up this process for r1det: the MuJoCo GL default, then triton's library (module docstring).

    Call it before anything imports ``mujoco`` or creates an OpenGL context; calling it again does
    nothing more.

    Returns:
        the OpenGL backend MuJoCo uses (``egl``, ``osmesa``, ``glfw``...).
    """
    global _prepared
    backend = gl_backend()
    if not _prepared:
        preload_triton()
        _prepared = True
    return backend
