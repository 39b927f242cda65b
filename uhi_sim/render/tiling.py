"""Pure-CPU tiling of the finer view (no GL): block rectangles of the refined faces and their merging.

The finer view (pixels ``render.refine`` times smaller) is rendered only where small faces are: the
bounding rectangle of the refined faces in each block of ``REFINE_BLOCK`` pixels (:func:`block_rects`),
neighbouring blocks merged 2 x 2 at a time where the pixels a merge adds cost less than the draws it
saves (:func:`merge_blocks`). :func:`extent` gives a triangle's span along an image axis.
"""

from __future__ import annotations

import numpy as np

#: [px of the finer view] the finer view is rendered as the bounding rectangle of the refined faces
#: in each block of this size (smaller blocks: fewer pixels, more draws); neighbouring blocks are then
#: merged, 2 x 2 at a time up to ``max_tile``, where the pixels a merge adds cost less than the draws
#: it saves (:func:`merge_blocks`)
REFINE_BLOCK = 1024

#: [px per face] what one more draw of the scene costs, in pixels of the finer view per face drawn:
#: each tile draws every face again (vertex work, clipping, the probe selection over all faces).
#: Measured on llvmpipe (demo, Gothenburg): a draw costs about as much as 4-9 pixels per face; the
#: low end is taken, so merging stays on the side of fewer pixels.
REFINE_PASS_PX_PER_FACE = 4.0


def extent(edges: np.ndarray, axis: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(lo, hi) (m,) float32: the span of a triangle's corners along ``axis``, relative to corner v0."""
    a = axis.astype(np.float32)
    e1 = edges[:, 0, 0] * a[0] + edges[:, 0, 1] * a[1] + edges[:, 0, 2] * a[2]
    e2 = edges[:, 1, 0] * a[0] + edges[:, 1, 1] * a[1] + edges[:, 1, 2] * a[2]
    zero = np.float32(0.0)
    return np.minimum(np.minimum(e1, e2), zero), np.maximum(np.maximum(e1, e2), zero)


def block_rects(x0: np.ndarray, y0: np.ndarray, x1: np.ndarray, y1: np.ndarray, block: int, nbx: int) -> dict:
    """Each block's bounding rectangle of the boxes that touch it, clipped to the block.

    Parameters
    ----------
    x0, y0, x1, y1 : (m,) int64
        [px] boxes ``[x0, x1) x [y0, y1)`` (empty ones are ignored).
    block : int
        [px] block side; block ``(bx, by)`` covers ``[bx, bx + 1) x [by, by + 1)`` times ``block``.
    nbx : int
        Blocks per row.

    Returns
    -------
    dict of (bx, by) -> [x0, y0, x1, y1]
        Only blocks some box touches; a box over several blocks counts in each (clipped).
    """
    ok = (x1 > x0) & (y1 > y0)
    x0, y0, x1, y1 = x0[ok], y0[ok], x1[ok], y1[ok]
    if not len(x0):
        return {}
    bx0, by0 = x0 // block, y0 // block
    nx, ny = (x1 - 1) // block - bx0 + 1, (y1 - 1) // block - by0 + 1
    n = nx * ny  # blocks per box: one for almost every box
    if n.max() == 1:  # every box inside one block: nothing to split or clip
        bx, by = bx0, by0
    else:
        box = np.repeat(np.arange(len(x0)), n)
        k = np.arange(int(n.sum())) - np.repeat(np.cumsum(n) - n, n)  # the block's number within its box's grid
        bx, by = bx0[box] + k % nx[box], by0[box] + k // nx[box]
        x0, y0 = np.maximum(x0[box], bx * block), np.maximum(y0[box], by * block)
        x1, y1 = np.minimum(x1[box], (bx + 1) * block), np.minimum(y1[box], (by + 1) * block)
    key = by * nbx + bx
    nb = int(key.max()) + 1  # blocks up to the last one touched, dense: no sort
    big, small = np.iinfo(np.int64).max, np.iinfo(np.int64).min
    lo_x, lo_y, hi_x, hi_y = np.full(nb, big), np.full(nb, big), np.full(nb, small), np.full(nb, small)
    np.minimum.at(lo_x, key, x0)
    np.minimum.at(lo_y, key, y0)
    np.maximum.at(hi_x, key, x1)
    np.maximum.at(hi_y, key, y1)
    keys = np.flatnonzero(lo_x != big)  # the blocks some box touches
    kby, kbx = np.divmod(keys, nbx)
    return {(int(a), int(b)): [int(c), int(d), int(e), int(f)]
            for a, b, c, d, e, f in zip(kbx, kby, lo_x[keys], lo_y[keys], hi_x[keys], hi_y[keys])}


def merge_blocks(rects: dict, block: int, max_tile: int, pass_px: float) -> list:
    """Merge the refined view's block rectangles bottom-up, 2 x 2 blocks at a time, where it pays.

    Parameters
    ----------
    rects : dict of (bx, by) -> [x0, y0, x1, y1]
        [px] each block's rectangle (its refined faces' bounding box clipped to the block).
    block : int
        [px] the blocks' side.
    max_tile : int
        [px] no merged rectangle grows beyond this side.
    pass_px : float
        [px] what one more draw of the scene costs, in pixels.

    Returns
    -------
    list of [x0, y0, x1, y1]
        Sorted by (y0, x0). Up to four blocks become one rectangle, their bounding box, when the pixels it
        adds cost less than the draws it saves. A group that stays apart is final, and so is every
        rectangle of the larger blocks it lies in, so rectangles never overlap and together cover
        every block's pixels: each refined face is still drawn wherever it lies, and the counts
        change only by the rounding of another tile matrix.
    """

    def px(r):
        return (r[2] - r[0]) * (r[3] - r[1])

    done, live, blocked = [], dict(rects), set()
    while 2 * block <= max_tile and len(live) > 1:
        groups: dict = {}
        for (bx, by), r in live.items():
            groups.setdefault((bx // 2, by // 2), []).append(r)
        blocked = {(bx // 2, by // 2) for bx, by in blocked}
        nxt = {}
        for key, rs in groups.items():
            if key in blocked:
                done += rs
            elif len(rs) == 1:
                nxt[key] = rs[0]
            else:
                box = [min(r[0] for r in rs), min(r[1] for r in rs), max(r[2] for r in rs), max(r[3] for r in rs)]
                if px(box) - sum(px(r) for r in rs) < (len(rs) - 1) * pass_px:
                    nxt[key] = box
                else:
                    done += rs
                    blocked.add(key)
        live, block = nxt, 2 * block
    return sorted(done + list(live.values()), key=lambda r: (r[1], r[0]))
