"""Persistently mapped GL buffers: the paper's outlook of persistent buffers and pinned memory.

moderngl offers ``write`` (``glBufferSubData``) and ``orphan`` (``glBufferData(NULL)``) only, so the
few GL 4.4/4.5 entry points this needs are taken from the driver through ``eglGetProcAddress`` (the
context is the EGL one of :mod:`uhi_sim.render.context`) and the buffer is handed to moderngl with
``Context.external_buffer`` for vertex arrays and storage bindings.

:class:`PersistentRing` holds one immutable buffer (``glNamedBufferStorage``) mapped once for
writing, persistent and coherent, split into two regions: each configuration is written straight into
the mapping (no staging copy, no fresh allocation as with orphaning, no implicit wait as with
sub-data updates), alternating regions, and a fence placed when a configuration is replaced guards its
region until the GPU has finished reading it.
"""

from __future__ import annotations

import ctypes
import ctypes.util
import os

import numpy as np

from uhi_sim.errors import GLUnavailableError

GL_MAP_WRITE_BIT = 0x0002
GL_MAP_PERSISTENT_BIT = 0x0040
GL_MAP_COHERENT_BIT = 0x0080
GL_SYNC_GPU_COMMANDS_COMPLETE = 0x9117
GL_SYNC_FLUSH_COMMANDS_BIT = 0x00000001
GL_TIMEOUT_EXPIRED = 0x911B
GL_CONDITION_SATISFIED = 0x911C
GL_WAIT_FAILED = 0x911D
#: [ns] one wait for a fence; a GPU still reading a region after this many seconds is waited for again
_WAIT_NS = 1_000_000_000

_FLAGS = GL_MAP_WRITE_BIT | GL_MAP_PERSISTENT_BIT | GL_MAP_COHERENT_BIT

_u, _i, _sz, _vp = ctypes.c_uint, ctypes.c_int, ctypes.c_ssize_t, ctypes.c_void_p
#: name -> (restype, argtypes)
_SIGNATURES = {
    "glCreateBuffers": (None, (_i, ctypes.POINTER(_u))),
    "glDeleteBuffers": (None, (_i, ctypes.POINTER(_u))),
    "glNamedBufferStorage": (None, (_u, _sz, _vp, _u)),
    "glMapNamedBufferRange": (_vp, (_u, _sz, _sz, _u)),
    "glUnmapNamedBuffer": (ctypes.c_ubyte, (_u,)),
    "glFenceSync": (_vp, (_u, _u)),
    "glClientWaitSync": (_u, (_vp, _u, ctypes.c_uint64)),
    "glDeleteSync": (None, (_vp,)),
    "glGetError": (_u, ()),
}
_GL: dict | None = None


def gl_functions() -> dict:
    """The GL entry points above, from ``eglGetProcAddress`` (loaded once).

    Raises
    ------
    GLUnavailableError
        Not the EGL backend, no libEGL, or a driver without GL 4.5's buffer storage functions.
    """
    global _GL
    if _GL is not None:
        return _GL
    backend = os.environ.get("UHI_SIM_GL_BACKEND", "egl")
    if backend != "egl":
        raise GLUnavailableError(f"render.strategy: persistent needs the EGL backend (UHI_SIM_GL_BACKEND is "
                                 f"{backend!r})")
    path = ctypes.util.find_library("EGL") or "libEGL.so.1"
    try:
        egl = ctypes.CDLL(path)
    except OSError as exc:
        raise GLUnavailableError(f"render.strategy: persistent: cannot load {path} ({exc})") from None
    egl.eglGetProcAddress.restype = ctypes.c_void_p
    egl.eglGetProcAddress.argtypes = [ctypes.c_char_p]
    out = {}
    for name, (restype, args) in _SIGNATURES.items():
        ptr = egl.eglGetProcAddress(name.encode())
        if not ptr:
            raise GLUnavailableError(f"render.strategy: persistent needs {name} (OpenGL 4.5); this driver has "
                                     "none: use render.strategy orphan or subdata")
        out[name] = ctypes.CFUNCTYPE(restype, *args)(ptr)
    _GL = out
    return out


class PersistentRing:
    """A GL buffer of two regions of ``region`` bytes each, mapped for writing once, for good.

    Parameters
    ----------
    ctx : moderngl.Context
        Current: the buffer belongs to it.
    region : int
        [B] size of each region.

    Attributes
    ----------
    buffer : moderngl.Buffer
        The GL buffer as moderngl sees it (for vertex arrays and storage bindings); never ``write``
        or ``read`` it through moderngl (it is mapped).
    """

    REGIONS = 2

    def __init__(self, ctx, region: int):
        gl = gl_functions()
        self._gl = gl
        self.region = int(region)  # exact: callers place their data at multiples of it
        if self.region <= 0:
            raise ValueError(f"a persistent ring needs regions of at least 1 B, not {region}")
        size = self.REGIONS * self.region
        name = ctypes.c_uint(0)
        gl["glCreateBuffers"](1, ctypes.byref(name))
        gl["glNamedBufferStorage"](name.value, size, None, _FLAGS)
        ptr = gl["glMapNamedBufferRange"](name.value, 0, size, _FLAGS)
        err = gl["glGetError"]()
        if not name.value or not ptr or err:
            raise GLUnavailableError(f"render.strategy: persistent: the driver refused a persistently mapped "
                                     f"buffer of {size} B (GL error 0x{err:04x})")
        self.name = name.value
        self.buffer = ctx.external_buffer(self.name, size)
        self._map = np.ctypeslib.as_array((ctypes.c_uint8 * size).from_address(ptr))
        self._fences: list = [None] * self.REGIONS
        self.waits = 0  # fences that were not yet signalled when a region was reused

    @property
    def nbytes(self) -> int:
        return self.REGIONS * self.region

    def retire(self, k: int) -> None:
        """Fence region ``k``: every GL command that reads it has been issued (its configuration is replaced)."""
        gl = self._gl
        if self._fences[k] is not None:
            gl["glDeleteSync"](self._fences[k])
        self._fences[k] = gl["glFenceSync"](GL_SYNC_GPU_COMMANDS_COMPLETE, 0)

    def claim(self, k: int) -> np.ndarray:
        """Region ``k`` as (region,) uint8, writable, once the GPU no longer reads it (its fence waited for)."""
        gl = self._gl
        fence = self._fences[k]
        if fence is not None:
            status = gl["glClientWaitSync"](fence, GL_SYNC_FLUSH_COMMANDS_BIT, 0)
            if status in (GL_TIMEOUT_EXPIRED, GL_CONDITION_SATISFIED):
                self.waits += 1  # the GPU was still reading the region
            while status == GL_TIMEOUT_EXPIRED:
                status = gl["glClientWaitSync"](fence, GL_SYNC_FLUSH_COMMANDS_BIT, _WAIT_NS)
            if status == GL_WAIT_FAILED:
                raise GLUnavailableError("render.strategy: persistent: waiting for the GPU failed")
            gl["glDeleteSync"](fence)
            self._fences[k] = None
        return self._map[k * self.region:(k + 1) * self.region]

    def release(self) -> None:
        gl = self._gl
        for f in self._fences:
            if f is not None:
                gl["glDeleteSync"](f)
        self._fences = [None] * self.REGIONS
        if self.buffer is not None:
            self._map = None
            gl["glUnmapNamedBuffer"](self.name)
            self.buffer.release()  # moderngl's side; it does not delete a buffer it did not create
            gl["glDeleteBuffers"](1, ctypes.byref(ctypes.c_uint(self.name)))
            self.buffer = None
