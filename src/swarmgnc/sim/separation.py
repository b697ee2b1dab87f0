"""Robot–robot clearances for the safety metrics: each robot's gap to its closest robot and the pairs in contact.

The engine asks this every guidance tick on the true positions, so it must stay cheap at 1,000 robots: one
compiled call bins the robots into a dense horizontal grid (about one robot per cell, cells no smaller than
two body diameters; a counting sort) and searches rings of cells around each robot until no unseen robot can
be closer than the best one found (a robot in ring r + 1 is at least r cell widths away horizontally, so at
least that in 3-D). The first ring is always searched whole, so every pair that touches is found.

Gaps are centre distance minus both radii (negative: the bodies overlap). Pairs of robots that are meant to
be close (a drone tracking a ground robot) are left out of the nearest gap, not out of the contacts.
"""

from __future__ import annotations

import math

import numpy as np

from swarmgnc.core.jit import njit

_MAX_CELLS_PER_ROBOT = 4  # the grid never has more than 4 N + 64 cells, however the team is spread


def grid_cell_size(p: np.ndarray, radii: np.ndarray) -> tuple[float, int, int]:
    """(cell width, columns, rows) of the horizontal grid for positions ``p`` (N, 3)."""
    n = len(p)
    body = 4.0 * float(np.max(radii)) if n else 1.0
    body = body if body > 0.0 else 1.0
    ext_x = float(np.ptp(p[:, 0])) if n else 0.0
    ext_y = float(np.ptp(p[:, 1])) if n else 0.0
    h = max(body, math.sqrt(max(ext_x, body) * max(ext_y, body) / max(n, 1)))
    while True:
        nx, ny = int(ext_x // h) + 1, int(ext_y // h) + 1
        if nx * ny <= _MAX_CELLS_PER_ROBOT * n + 64:
            return h, nx, ny
        h *= 1.5


@njit
def _is_excluded(a, b, n, excluded):
    """(a, b) with a < b is in the sorted keys ``excluded`` (a·n + b)."""
    if excluded.shape[0] == 0:
        return False
    key = a * n + b
    k = np.searchsorted(excluded, key)
    return k < excluded.shape[0] and excluded[k] == key


@njit
def nearest_gaps(p, radii, excluded, h, nx, ny, gap_out, touch_out):
    """Each robot's gap to its closest robot (``gap_out``, inf when alone) and the touching pairs (a < b) in
    ``touch_out`` (rows, at most its length); returns the number of touching pairs found (which may exceed
    the rows given: then call again with more)."""
    n = p.shape[0]
    x0 = np.inf
    y0 = np.inf
    r_max = 0.0
    for i in range(n):
        x0 = min(x0, p[i, 0])
        y0 = min(y0, p[i, 1])
        r_max = max(r_max, radii[i])
    # counting sort of the robots into cells
    cx = np.empty(n, dtype=np.int64)
    cy = np.empty(n, dtype=np.int64)
    start = np.zeros(nx * ny + 1, dtype=np.int64)
    for i in range(n):
        cx[i] = min(int((p[i, 0] - x0) / h), nx - 1)
        cy[i] = min(int((p[i, 1] - y0) / h), ny - 1)
        start[cx[i] * ny + cy[i] + 1] += 1
    for c in range(nx * ny):
        start[c + 1] += start[c]
    fill = start[:-1].copy()
    order = np.empty(n, dtype=np.int64)
    for i in range(n):
        c = cx[i] * ny + cy[i]
        order[fill[c]] = i
        fill[c] += 1
    n_touch = 0
    rings = max(nx, ny)
    for i in range(n):
        best = np.inf
        for r in range(rings + 1):
            if r >= 2 and best <= (r - 1) * h - radii[i] - r_max:
                break  # ring r and beyond are farther than the best gap
            for gx in range(max(cx[i] - r, 0), min(cx[i] + r, nx - 1) + 1):
                edge_x = gx == cx[i] - r or gx == cx[i] + r
                step = 1 if edge_x else 2 * r  # inside the ring only its two rows
                gy = cy[i] - r
                while gy <= cy[i] + r:
                    if 0 <= gy < ny:
                        c = gx * ny + gy
                        for k in range(start[c], start[c + 1]):
                            j = order[k]
                            if j == i:
                                continue
                            d0 = p[i, 0] - p[j, 0]
                            d1 = p[i, 1] - p[j, 1]
                            d2 = p[i, 2] - p[j, 2]
                            gap = math.sqrt(d0 * d0 + d1 * d1 + d2 * d2) - radii[i] - radii[j]
                            if gap < 0.0 and i < j:
                                if n_touch < touch_out.shape[0]:
                                    touch_out[n_touch, 0] = i
                                    touch_out[n_touch, 1] = j
                                n_touch += 1
                            if gap < best and not _is_excluded(min(i, j), max(i, j), n, excluded):
                                best = gap
                    gy += step if r > 0 else 1
        gap_out[i] = best
    return n_touch


def clearances(p: np.ndarray, radii: np.ndarray, excluded_pairs=()) -> tuple[np.ndarray, list[tuple[int, int]]]:
    """(each robot's gap to its closest robot — tracking pairs in ``excluded_pairs`` left out — and the pairs
    (a < b) whose bodies overlap)."""
    p = np.ascontiguousarray(p, dtype=float)
    radii = np.ascontiguousarray(radii, dtype=float)
    n = len(p)
    finite = np.isfinite(p).all(axis=1)
    if not finite.all():  # a robot whose state blew up is nowhere: the others are measured without it
        keep = np.flatnonzero(finite)
        back = {a: k for k, a in enumerate(keep.tolist())}
        sub = [(back[a], back[b]) for a, b in excluded_pairs if a in back and b in back]
        gaps_kept, touch_kept = clearances(p[keep], radii[keep], sub)
        gaps = np.full(n, np.inf)
        gaps[keep] = gaps_kept
        return gaps, [(int(keep[a]), int(keep[b])) for a, b in touch_kept]
    keys = sorted({min(a, b) * n + max(a, b) for a, b in excluded_pairs})
    excluded = np.array(keys, dtype=np.int64)
    h, nx, ny = grid_cell_size(p, radii)
    gaps = np.empty(n)
    touch = np.empty((16, 2), dtype=np.int64)
    found = nearest_gaps(p, radii, excluded, h, nx, ny, gaps, touch)
    if found > len(touch):
        touch = np.empty((found, 2), dtype=np.int64)
        nearest_gaps(p, radii, excluded, h, nx, ny, gaps, touch)
    return gaps, [(int(a), int(b)) for a, b in touch[:found]]
