"""MuJoCo's OpenGL backend for offscreen rendering, chosen before anything imports ``mujoco``.

MuJoCo reads ``MUJOCO_GL`` once, when it is first imported, so the choice is made at the start
of the command line (``spider_mjx.cli``) and of the test suite. This module imports nothing heavy.
"""

from __future__ import annotations

import ctypes.util
import os


def use_headless_gl() -> None:
    """Pick EGL on a Linux machine without a display whose EGL library can be loaded, unless MUJOCO_GL is set.

    Without a loadable libEGL nothing is chosen: MuJoCo then imports as usual, and a video request
    is refused in one sentence (``video.check_available``) instead of every command failing.
    """
    headless = not (os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY"))
    if os.uname().sysname == "Linux" and headless and ctypes.util.find_library("EGL"):
        os.environ.setdefault("MUJOCO_GL", "egl")
