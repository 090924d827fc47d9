"""The OpenGL back-end MuJoCo renders with, chosen before mujoco is imported.

MuJoCo (and dm_control) read `MUJOCO_GL` once, when they are imported. `choose_backend` picks
it, as dm_control does, when it is unset: nothing (GLFW, the display's) when DISPLAY or
WAYLAND_DISPLAY is set; else "egl" (a GPU, or Mesa's software EGL) when libEGL is found, else
"osmesa" when libOSMesa is, else "disable" (no rendering, and no GLFW warnings on a headless
machine). A `MUJOCO_GL` already set is kept. `exosim.envs` calls it on import, before its modules
import mujoco; a process that imported mujoco earlier keeps that import's back-end.
"""

from __future__ import annotations

import ctypes.util
import os
from collections.abc import Callable, Mapping

DISABLED = ("disable", "disabled", "off", "false", "0")
"""`MUJOCO_GL` values that turn rendering off (MuJoCo's)."""
HEADLESS_BACKENDS = (("egl", "EGL"), ("osmesa", "OSMesa"))
"""(MUJOCO_GL value, library name), in the order tried on a machine without a display."""


def choose_backend(environ: Mapping[str, str] = os.environ,
                   find_library: Callable[[str], str | None] = ctypes.util.find_library,
                   ) -> str | None:
    """The `MUJOCO_GL` to run with (None: leave it unset, GLFW on the display)."""
    if "MUJOCO_GL" in environ:
        return environ["MUJOCO_GL"]
    if environ.get("DISPLAY") or environ.get("WAYLAND_DISPLAY"):
        return None
    for backend, library in HEADLESS_BACKENDS:
        if find_library(library):
            return backend
    return DISABLED[0]


def set_backend() -> None:
    """Sets `MUJOCO_GL` to `choose_backend()` when it is unset (and a choice is needed)."""
    backend = choose_backend()
    if backend is not None:
        os.environ.setdefault("MUJOCO_GL", backend)


def rendering_advice() -> str:
    """What to set so that offscreen rendering works, given this process's `MUJOCO_GL`."""
    current = os.environ.get("MUJOCO_GL")
    if current is not None and current.lower().strip() in DISABLED:
        return (f"rendering is off in this process (MUJOCO_GL={current}); start it with "
                f"MUJOCO_GL=egl (a GPU or Mesa's EGL) or MUJOCO_GL=osmesa (software), e.g. "
                f"`MUJOCO_GL=egl exosim env-check`")
    return (f"MUJOCO_GL={current or '(unset: GLFW, which needs a display)'} could not render "
            f"here; start the process with another of MUJOCO_GL=egl or MUJOCO_GL=osmesa "
            f"(needs libOSMesa)")
