"""Choosing MuJoCo's OpenGL backend for offscreen rendering, without importing MuJoCo.

MuJoCo reads `MUJOCO_GL` once, when `mujoco` is first imported, and its default (GLFW) needs a display. On a
machine without one (a server, a container, CI), `choose_gl_backend` picks EGL (GPU or Mesa's software EGL)
or else OSMesa (software) by the libraries present, so it must run before anything imports `mujoco`. A value
the user set is always kept.
"""

from __future__ import annotations

import ctypes.util
import os
import sys
from collections.abc import MutableMapping

from rap.util.errors import UserError

__all__ = ["GL_INSTALL_HINT", "choose_gl_backend", "has_display"]

# (MUJOCO_GL value, library name for ctypes.util.find_library), in order of preference
HEADLESS_BACKENDS = (("egl", "EGL"), ("osmesa", "OSMesa"))
GL_INSTALL_HINT = ("install EGL (`apt install libegl1`) or OSMesa (`apt install libosmesa6`), or run where a "
                   "display is available; MUJOCO_GL=egl|osmesa picks one")


def has_display(environ: MutableMapping[str, str] = os.environ) -> bool:
    """Whether a window system is reachable: always on macOS and Windows, DISPLAY or WAYLAND_DISPLAY on Linux."""
    if not sys.platform.startswith("linux"):
        return True
    return bool(environ.get("DISPLAY") or environ.get("WAYLAND_DISPLAY"))


def choose_gl_backend(environ: MutableMapping[str, str] = os.environ, *, strict: bool = False) -> str | None:
    """Set `MUJOCO_GL` for a headless machine, if the user has not; returns the backend in effect (None: the
    platform default, which is right where there is a display).

    With `strict`, a headless machine with neither EGL nor OSMesa raises UserError naming what to install;
    otherwise it is left to fail when a renderer is made. It has no effect on a `mujoco` imported before it.
    """
    chosen = environ.get("MUJOCO_GL")
    if chosen:
        return chosen
    if has_display(environ):
        return None
    for backend, library in HEADLESS_BACKENDS:
        if ctypes.util.find_library(library):
            environ["MUJOCO_GL"] = backend
            return backend
    if strict:
        raise UserError(f"no display and no headless OpenGL for MuJoCo to render with: {GL_INSTALL_HINT}")
    return None
