"""Render targets and counters on the GPU: the index map and depth buffer of a tile, the per-face-id
counter buffers and their preallocated CPU copies, and the buffer helpers the renderer grows.
"""

from __future__ import annotations

import numpy as np


def grown(ctx, buf, nbytes: int):
    """``buf`` if it holds ``nbytes``, else a new buffer of at least that size (the old one released)."""
    if buf is not None and buf.size >= nbytes:
        return buf
    if buf is not None:
        buf.release()
    return ctx.buffer(reserve=max(int(nbytes), 4096))


def copy_whole(ctx, dst: "Target", src: "Target") -> None:
    """Copy ``src``'s index and depth buffers into ``dst`` (the same size), whole and unscissored.

    A blit of a whole framebuffer into one of its size and format is a plain copy. Blitting with the
    stash still bound and scissored to a smaller tile, llvmpipe drew the copy with a shader instead,
    taking the 24-bit depths through float and back: a fifth of them came back one step off, which
    flipped probes that tie with the DSM (tests/test_frame.py).
    """
    dst.fbo.use()
    dst.fbo.scissor = None
    ctx.copy_framebuffer(dst.fbo, src.fbo)


def cpu_counters(n: int) -> list[np.ndarray]:
    """Three (n,) uint32 arrays: CPU copies of a :class:`Counters`' totals, hits and visible counts."""
    return [np.empty(n, dtype=np.uint32) for _ in range(3)]


class Counters:
    """Per-face-id counters on the GPU (totals, hits, visible) and their preallocated CPU copies."""

    def __init__(self, ctx):
        self.ctx = ctx
        self.cap = 0
        self.bufs = None
        self.arrays = None

    def ensure(self, n_ids: int) -> None:
        if n_ids <= self.cap:
            return
        cap = max(n_ids, int(self.cap * 1.25))
        self.release()
        self.bufs = [self.ctx.buffer(reserve=cap * 4) for _ in range(3)]  # totals, hits, visible
        self.arrays = None  # the CPU copies, allocated on the first read into them
        self.cap = cap

    def clear(self, n_ids: int) -> None:
        self.ensure(n_ids)
        for b in self.bufs:
            b.clear(size=n_ids * 4)

    def bind(self) -> None:
        for i, b in enumerate(self.bufs):
            b.bind_to_storage_buffer(i)

    def read(self, n_ids: int, arrays: list | None = None) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(visible, total, hits) (n_ids,) uint32 views, read into ``arrays`` (three uint32 arrays of at
        least ``n_ids``) or into this object's own preallocated copies."""
        if arrays is None:
            if self.arrays is None:
                self.arrays = cpu_counters(self.cap)
            arrays = self.arrays
        out = []
        for b, a in zip(self.bufs, arrays):
            v = a[:n_ids]
            b.read_into(v, size=n_ids * 4)
            out.append(v)
        total, hits, visible = out
        return visible, total, hits

    def release(self) -> None:
        for b in self.bufs or []:
            b.release()
        self.bufs = None
        self.cap = 0


class Target:
    """A framebuffer: R32UI index texture (readable by the counting shader) + 24-bit depth."""

    def __init__(self, ctx, size: tuple[int, int]):
        self.color = ctx.texture(size, 1, dtype="u4")
        self.depth = ctx.depth_texture(size)  # read by the probes (probe.comp) as plain values
        self.depth.compare_func = ""
        self.fbo = ctx.framebuffer(color_attachments=[self.color], depth_attachment=self.depth)
        self.size = size

    def release(self) -> None:
        self.fbo.release()  # the framebuffer first, then what was attached to it
        self.color.release()
        self.depth.release()
