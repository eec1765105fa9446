"""The offscreen GL backend: EGL by default, one clear error when there is none.

Why its own module: ``mujoco`` reads ``MUJOCO_GL`` once, at import, so the choice must
be made before any renderer exists, and every caller (rendering, recording, training's
optional pictures) needs the same "no GL here" error and the same warn-once wrapper.
``MUJOCO_GL=egl`` is the default (Mesa's EGL renders on the CPU on these machines,
docs/design.md "Rendering backend").
"""

from __future__ import annotations

import os

os.environ.setdefault("MUJOCO_GL", "egl")  # before mujoco is imported, where we are first

import platform  # noqa: E402
import sys  # noqa: E402
import warnings  # noqa: E402
from collections.abc import Callable  # noqa: E402
from typing import Any, TypeVar  # noqa: E402

try:
    import mujoco  # noqa: E402
except RuntimeError as _e:  # mujoco refuses an unknown MUJOCO_GL at import: a user error, one line
    if "MUJOCO_GL" not in str(_e):
        raise
    print(f"error: {_e} (unset it for EGL, the default here, or use egl, osmesa or glfw)",
          file=sys.stderr)
    raise SystemExit(2) from None

DEFAULT_WIDTH = 320  # px
DEFAULT_HEIGHT = 240  # px


class GLUnavailable(RuntimeError):
    """No OpenGL backend could create an offscreen context."""


def _ensure_egl_default() -> None:
    """If mujoco was imported before this module and nobody chose a backend, use EGL.

    ``mujoco`` reads ``MUJOCO_GL`` once, at import; with it unset it picks GLFW,
    which needs a display these machines do not have. When the user did set
    ``MUJOCO_GL`` we respect it.
    """
    try:  # GL: imported here, optional, and absent in other mujoco layouts
        from mujoco.rendering.classic import gl_context
    except ImportError:  # pragma: no cover - other mujoco layouts
        return
    chosen = getattr(gl_context, "_MUJOCO_GL", None)
    if chosen == "" and platform.system() == "Linux" and os.environ.get("MUJOCO_GL", "") == "egl":
        try:  # GL: loading EGL can fail on a machine without it; only then is it needed
            from mujoco.egl import GLContext as EGLContext
        except Exception:  # noqa: BLE001 - reported when a renderer is created
            return
        gl_context.GLContext = EGLContext  # type: ignore[attr-defined]
        gl_context._MUJOCO_GL = "egl"  # type: ignore[attr-defined]


_ensure_egl_default()


def gl_backend() -> str:
    """The backend mujoco will use ('egl', 'osmesa', 'glfw', ...)."""
    try:  # GL: optional, see _ensure_egl_default
        from mujoco.rendering.classic import gl_context

        return str(getattr(gl_context, "_MUJOCO_GL", "") or "glfw")
    except ImportError:  # pragma: no cover
        return os.environ.get("MUJOCO_GL", "") or "glfw"


def make_renderer(model: mujoco.MjModel, width: int = DEFAULT_WIDTH,
                  height: int = DEFAULT_HEIGHT) -> mujoco.Renderer:
    """A ``mujoco.Renderer``, or :class:`GLUnavailable` saying which backend failed and why."""
    if width > model.vis.global_.offwidth or height > model.vis.global_.offheight:
        raise ValueError(
            f"render size {width}x{height} exceeds the scene's offscreen buffer "
            f"{model.vis.global_.offwidth}x{model.vis.global_.offheight} (crossing.xml <visual><global>)")
    try:
        return mujoco.Renderer(model, height=height, width=width)
    except Exception as e:  # noqa: BLE001 - any backend failure means "no GL here"
        raise GLUnavailable(
            f"no OpenGL backend for offscreen rendering (MUJOCO_GL={gl_backend()!r}): {e}. "
            "On a headless Linux machine install Mesa's EGL (libegl1, libgl1-mesa-dri) and set "
            "MUJOCO_GL=egl (the default here), or MUJOCO_GL=osmesa with libosmesa6.") from e


_warned: set[str] = set()
T = TypeVar("T")


def render_safely(fn: Callable[..., T], *args: Any, **kwargs: Any) -> T | None:
    """Call a rendering function; on any failure warn once per process and return None.

    Training and evaluation wrap every optional rendering call in this, so a machine
    without GL (or a broken driver) never loses a run for a picture.
    """
    try:
        return fn(*args, **kwargs)
    except Exception as e:  # noqa: BLE001 - rendering is optional by contract
        key = type(e).__name__
        if key not in _warned:
            _warned.add(key)
            warnings.warn(f"rendering disabled: {e}", RuntimeWarning, stacklevel=2)
        return None
