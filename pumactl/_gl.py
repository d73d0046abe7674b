"""Choose MuJoCo's OpenGL backend (``MUJOCO_GL``) before ``mujoco`` is imported.

MuJoCo's Python bindings read ``MUJOCO_GL`` once, when ``mujoco`` is first imported, and bind
``mujoco.GLContext`` / ``mujoco.Renderer`` to that backend for the life of the process. With the
variable unset they use GLFW, which needs a display. Importing this module (it has no
dependencies and never imports ``mujoco``) makes the choice:

1. ``MUJOCO_GL`` set by the user: respected, nothing is probed. A value MuJoCo does not
   know (``MUJOCO_GL=bogus`` makes ``import mujoco`` raise) is replaced by ``disable``, so
   that simulation, which needs no OpenGL, still works; rendering then raises
   :class:`RenderError` naming the bad value (kept for subprocesses in
   ``PUMACTL_INVALID_MUJOCO_GL``).
2. Not Linux, or a display (``DISPLAY`` / ``WAYLAND_DISPLAY``): left unset (GLFW).
3. Headless Linux: ``egl`` if an EGL display can be initialised on a device (the same probe
   MuJoCo's EGL backend makes, through ``ctypes``: ~1 ms when libEGL is missing, ~40 ms with
   Mesa's software driver, once per process), else ``osmesa`` if ``libOSMesa`` loads, else
   nothing is set and :func:`ensure_gl_backend` raises :class:`RenderError` saying what to
   install. ``PYOPENGL_PLATFORM=egl|osmesa``, if set, is taken as the choice.

Importing this module never raises, so simulation without any OpenGL still works; only
rendering calls :func:`ensure_gl_backend`. Code that imports ``mujoco`` before any ``pumactl``
module must set ``MUJOCO_GL`` itself (``pumactl.render`` still renders in that case, because
it creates its OpenGL contexts from the chosen backend directly).
"""

from __future__ import annotations

import ctypes
import os
import sys

__all__ = ["RenderError", "backend", "ensure_gl_backend", "install_hint", "select_backend"]

_EGL_LIBS = ("libEGL.so.1", "libEGL.so")
_OSMESA_LIBS = ("libOSMesa.so.8", "libOSMesa.so.6", "libOSMesa.so")
_EGL_PLATFORM_DEVICE_EXT = 0x313F

INSTALL_HINT = (
    "install EGL (Debian/Ubuntu: apt-get install libegl1 libgl1-mesa-dri) or OSMesa "
    "(apt-get install libosmesa6 and set MUJOCO_GL=osmesa)"
)


def install_hint(name: str | None) -> str:
    """What to do when the OpenGL backend ``name`` cannot render (one line, Debian names)."""
    if name == "osmesa":
        return "install OSMesa (Debian/Ubuntu: apt-get install libosmesa6), or use MUJOCO_GL=egl"
    if name == "egl":
        return ("install EGL (Debian/Ubuntu: apt-get install libegl1 libgl1-mesa-dri), or use "
                "OSMesa (apt-get install libosmesa6 and set MUJOCO_GL=osmesa)")
    if name in ("glfw", "glx", "", None):
        shown = os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY") or "unset"
        return (f"GLFW needs a working display (DISPLAY={shown}); for off-screen rendering "
                "set MUJOCO_GL=egl (Debian/Ubuntu: apt-get install libegl1 libgl1-mesa-dri)")
    return f"MUJOCO_GL={name!r} is not an off-screen backend; use MUJOCO_GL=egl or osmesa"


class RenderError(RuntimeError):
    """Rendering is impossible here (no usable OpenGL backend) or failed in OpenGL."""


_state: dict[str, str | None] = {}


def _headless() -> bool:
    return sys.platform.startswith("linux") and not (
        os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY")
    )


def _load(names: tuple[str, ...]) -> ctypes.CDLL | None:
    for name in names:
        try:
            return ctypes.CDLL(name)
        except OSError:
            continue
    return None


def egl_works() -> bool:
    """Whether an EGL display can be initialised on some device (no context is kept)."""
    egl = _load(_EGL_LIBS)
    if egl is None:
        return False
    try:
        egl.eglGetProcAddress.restype = ctypes.c_void_p
        egl.eglGetProcAddress.argtypes = [ctypes.c_char_p]
        query_ptr = egl.eglGetProcAddress(b"eglQueryDevicesEXT")
        display_ptr = egl.eglGetProcAddress(b"eglGetPlatformDisplayEXT")
        if not query_ptr or not display_ptr:
            return False
        query_devices = ctypes.CFUNCTYPE(
            ctypes.c_uint, ctypes.c_int, ctypes.POINTER(ctypes.c_void_p),
            ctypes.POINTER(ctypes.c_int),
        )(query_ptr)
        platform_display = ctypes.CFUNCTYPE(
            ctypes.c_void_p, ctypes.c_uint, ctypes.c_void_p, ctypes.c_void_p
        )(display_ptr)
        egl.eglInitialize.argtypes = [ctypes.c_void_p, ctypes.c_void_p, ctypes.c_void_p]
        egl.eglInitialize.restype = ctypes.c_uint
        egl.eglTerminate.argtypes = [ctypes.c_void_p]
        devices = (ctypes.c_void_p * 16)()
        count = ctypes.c_int(0)
        if not query_devices(16, devices, ctypes.byref(count)):
            return False
        for i in range(count.value):
            display = platform_display(_EGL_PLATFORM_DEVICE_EXT, devices[i], None)
            if display and egl.eglInitialize(display, None, None):
                egl.eglTerminate(display)
                return True
    except (AttributeError, OSError, ValueError):
        return False
    return False


def osmesa_loads() -> bool:
    """Whether ``libOSMesa`` can be loaded."""
    return _load(_OSMESA_LIBS) is not None


_GL_OFF = ("disable", "disabled", "off", "false", "0")
_GL_ON = ("enable", "enabled", "on", "true", "1", "glfw", "")
_INVALID_ENV = "PUMACTL_INVALID_MUJOCO_GL"


def _valid_values() -> tuple[str, ...]:
    """The ``MUJOCO_GL`` values ``import mujoco`` accepts on this platform (its own list)."""
    extra = {"linux": ("glx", "egl", "osmesa"), "win32": ("wgl",), "darwin": ("cgl",)}
    return _GL_OFF + _GL_ON + extra.get(sys.platform, ())


def select_backend() -> str | None:
    """Set ``MUJOCO_GL`` for a headless Linux process if the user has not; never raises.

    Returns:
        The backend rendering will use (``"egl"``, ``"osmesa"``, ``"glfw"``, or the user's
        ``MUJOCO_GL`` value, lower case), or ``None`` when the machine is headless and neither
        EGL nor OSMesa works. The result is cached for the process.
    """
    if "choice" in _state:
        return _state["choice"]
    user = os.environ.get("MUJOCO_GL", "").strip().lower()
    choice: str | None
    if user in _GL_OFF and os.environ.get(_INVALID_ENV):
        _state["invalid"] = os.environ[_INVALID_ENV]  # a parent replaced a bad value
        choice = None
    elif user and user not in _valid_values():
        _state["invalid"] = os.environ["MUJOCO_GL"]
        os.environ[_INVALID_ENV] = os.environ["MUJOCO_GL"]
        os.environ["MUJOCO_GL"] = "disable"  # else `import mujoco` raises
        choice = None
    elif user:
        choice = user
    elif not _headless():
        choice = "glfw"
    else:
        pyopengl = os.environ.get("PYOPENGL_PLATFORM", "").strip().lower()
        if pyopengl in ("egl", "osmesa"):
            choice = pyopengl
        elif egl_works():
            choice = "egl"
        elif osmesa_loads():
            choice = "osmesa"
        else:
            choice = None
        if choice is not None:
            # Too late for the bindings if mujoco is already imported, but harmless, and
            # inherited by subprocesses.
            os.environ["MUJOCO_GL"] = choice
    _state["choice"] = choice
    return choice


def backend() -> str | None:
    """The backend chosen by :func:`select_backend` (``None``: no usable backend)."""
    return select_backend()


def ensure_gl_backend() -> str:
    """Make sure an OpenGL backend is chosen for rendering, and return its name.

    A user's ``MUJOCO_GL=egl`` / ``osmesa`` is checked too (once per process): MuJoCo itself
    fails with an obscure ``AttributeError`` inside PyOpenGL at ``import mujoco`` when
    ``MUJOCO_GL=osmesa`` and libOSMesa is missing.

    Returns:
        ``"egl"``, ``"osmesa"``, ``"glfw"`` or the user's ``MUJOCO_GL`` value.

    Raises:
        RenderError: headless machine where neither EGL nor OSMesa can be used, or the
            user's ``MUJOCO_GL`` names a backend whose library is missing; the one-line
            message says which Debian packages to install.
    """
    choice = select_backend()
    if "invalid" in _state:
        raise RenderError(f"MUJOCO_GL={_state['invalid']!r} is not a value MuJoCo knows "
                          f"(valid here: {', '.join(v for v in _valid_values() if v)}); "
                          "for off-screen rendering use MUJOCO_GL=egl or osmesa")
    if choice in _GL_OFF:
        raise RenderError(f"MUJOCO_GL={choice} turns OpenGL off; unset it, or use "
                          "MUJOCO_GL=egl or osmesa for off-screen rendering")
    if choice is None:
        raise RenderError(
            "no OpenGL backend for headless rendering: no EGL device could be initialised "
            f"and libOSMesa is not installed; {INSTALL_HINT}"
        )
    if "checked" not in _state:
        if choice == "osmesa" and not osmesa_loads():
            raise RenderError(f"MUJOCO_GL=osmesa but libOSMesa cannot be loaded; "
                              f"{install_hint('osmesa')}")
        if choice == "egl" and not egl_works():
            raise RenderError(f"MUJOCO_GL=egl but no EGL device could be initialised; "
                              f"{install_hint('egl')}")
        _state["checked"] = choice
    return choice


select_backend()
