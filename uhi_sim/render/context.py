"""The one place that creates the OpenGL context.

Every GL resource in uhi-sim comes from the context made here. The context is headless (EGL):
Mesa llvmpipe on a machine without a GPU, the vendor driver (NVIDIA, ...) where one is present.

Environment variables:

``UHI_SIM_GL_DEVICE``
    Index of the EGL device to render on (``eglQueryDevicesEXT`` order; default 0). On a machine
    with several GPUs, one process per GPU runs with ``UHI_SIM_GL_DEVICE=0``, ``1``, ...; with the
    vendor's driver and Mesa both installed, Mesa's software device is usually listed last. The run's
    summary names the renderer it got.
``UHI_SIM_GL_BACKEND``
    glcontext backend (default ``egl``).
"""

from __future__ import annotations

import contextlib
import os
from collections.abc import Iterator

import moderngl

from uhi_sim.errors import ConfigError, GLUnavailableError
from uhi_sim.render.store import strategy_class

#: GL 4.3 core is needed for shader storage buffers and atomics in fragment shaders.
REQUIRED_GL = 430

_HINT = ("install Mesa's EGL/GL drivers: apt-get install libegl1 libegl-mesa0 libgl1-mesa-dri "
         "(or the GPU vendor's EGL driver)")


def create_context(require: int = REQUIRED_GL):
    """A standalone moderngl context through EGL.

    Raises
    ------
    GLUnavailableError
        No EGL/GL could be loaded, or its version is below ``require``; the message names the
        Debian packages to install.
    """
    backend = os.environ.get("UHI_SIM_GL_BACKEND", "egl")
    settings, where = {}, ""
    device = os.environ.get("UHI_SIM_GL_DEVICE", "").strip()
    if device:
        if not device.isdigit():
            raise GLUnavailableError(f"UHI_SIM_GL_DEVICE: {device!r} is not an EGL device index (0, 1, ...)")
        settings["device_index"] = int(device)
        where = f" device {int(device)} (UHI_SIM_GL_DEVICE)"
    try:
        ctx = moderngl.create_standalone_context(require=require, backend=backend, **settings)
    except Exception as exc:  # glcontext raises plain Exceptions
        first = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
        raise GLUnavailableError(f"no usable OpenGL {require // 100}.{require % 100 // 10} context through "
                                 f"{backend.upper()}{where} ({first}); {_HINT}") from None
    if ctx.version_code < require:
        version = ctx.version_code
        ctx.release()
        raise GLUnavailableError(f"OpenGL {version / 100:.1f} found, {require / 100:.1f} needed; {_HINT}")
    return ctx


@contextlib.contextmanager
def gl_context(require: int = REQUIRED_GL) -> Iterator:
    """``with gl_context() as ctx:`` a context released on exit."""
    ctx = create_context(require)
    try:
        yield ctx
    finally:
        ctx.release()


def check_gl(max_tile: int | None = None, require: int = REQUIRED_GL, strategy: str | None = None) -> str:
    """Create and release a context, so a run fails before it writes anything where GL is missing.

    Parameters
    ----------
    max_tile : int, optional
        [px] ``render.max_tile``; refused when larger than the driver's largest render target.
    strategy : str, optional
        ``render.strategy``: its class's ``check`` runs (``persistent`` needs GL 4.5's buffer storage
        entry points).

    Returns
    -------
    str
        The renderer (:func:`describe`).

    Raises
    ------
    GLUnavailableError
        No usable GL (the message names the Debian packages).
    ConfigError
        ``render.max_tile`` exceeds ``GL_MAX_RENDERBUFFER_SIZE`` or ``GL_MAX_VIEWPORT_DIMS``.
    """
    with gl_context(require) as ctx:
        info = ctx.info
        dims = info.get("GL_MAX_VIEWPORT_DIMS") or (0, 0)
        limit = min(int(info.get("GL_MAX_RENDERBUFFER_SIZE") or 0), *(int(d) for d in dims))
        if max_tile is not None and 0 < limit < max_tile:
            raise ConfigError(f"render.max_tile: {max_tile} px is more than this GL's largest render target "
                              f"({limit} px, {describe(ctx)}); use render.max_tile <= {limit}")
        if strategy is not None:
            strategy_class(strategy).check()  # persistent: GL 4.5's buffer storage entry points
        return describe(ctx)


def describe(ctx) -> str:
    """One line naming the renderer, e.g. 'llvmpipe (LLVM 15.0.6, 256 bits), OpenGL 4.5'."""
    info = ctx.info
    return f"{info.get('GL_RENDERER', '?')}, OpenGL {info.get('GL_VERSION', '?')}"
