"""Compiled kernels of ``policies.memory``: the memory block and the memory update for a
batch of rows, loop by loop.

Why: in the asynchronous runtime a policy acts for one robot at a time, and the numpy
version of the search memory spent about 300 µs per decision in 40-odd small array
operations, more than the network itself. These kernels compute the very same floats:
every value goes through the same float32 / float64 steps as the numpy code, and sums
follow numpy's order (``pairwise_sum``: eight interleaved partial sums for up to 128
terms), so a policy acts exactly as before; ``tests/policies/test_memory_kernels.py``
holds the two equal bit for bit. ``Memory`` uses them where that order is known (grids
of up to 128 cells, the default 10 x 10 among them) and the numpy code elsewhere.
"""

from __future__ import annotations

import numpy as np
from numba import njit

PAIRWISE_BLOCK = 128  # numpy's PW_BLOCKSIZE: sums up to this length use one 8-way pass
FAR = int(np.iinfo(np.int64).max)  # the distance of a cell without a remembered box


@njit(cache=True)
def _pairwise_sum(a: np.ndarray, n: int) -> float:
    """numpy's ``sum`` of the float64 ``a[:n]`` (n <= 128), in numpy's order."""
    if n < 8:
        res = 0.0
        for i in range(n):
            res += a[i]
        return res
    r = np.empty(8)
    for j in range(8):
        r[j] = a[j]
    i = 8
    while i < n - (n % 8):
        for j in range(8):
            r[j] += a[i + j]
        i += 8
    res = ((r[0] + r[1]) + (r[2] + r[3])) + ((r[4] + r[5]) + (r[6] + r[7]))
    while i < n:
        res += a[i]
        i += 1
    return res


@njit(cache=True)
def _own_cell(obs: np.ndarray, k: int, scale: int) -> tuple[np.int64, np.int64]:
    """Row and column of observation ``k``'s robot (its ``row, col`` entries, as
    ``Memory.row_col``: float32 products, rounded)."""
    d = obs.shape[1]
    r = np.int64(np.rint(obs[k, d - 3] * np.float32(scale)))
    c = np.int64(np.rint(obs[k, d - 2] * np.float32(scale)))
    return r, c


@njit(cache=True)
def features_kernel(
    out: np.ndarray,
    obs: np.ndarray,
    rows: np.ndarray,
    last: np.ndarray,
    cells: np.ndarray,
    clock: np.ndarray,
    seen: np.ndarray,
    boxes: np.ndarray,
    grid: int,
    dr: np.ndarray,
    dc: np.ndarray,
    sight: np.ndarray,
    n_actions: int,
    visits: bool,
    search: bool,
    stale_cap: int,
    heavy: np.float32,
) -> None:
    """``Memory.features`` into ``out`` (float32 [R, size], zeroed)."""
    scale = max(grid - 1, 1)
    n_cells = grid * grid
    ages = np.empty(n_cells)  # steps since each cell was in view, capped, over the cap
    weights = np.empty(n_cells, dtype=np.float32)
    terms = np.empty(n_cells)
    for k in range(obs.shape[0]):
        row = rows[k]
        if last[row] >= 0:
            out[k, last[row]] = 1.0
        r, c = _own_cell(obs, k, scale)
        if visits:
            here = r * grid + c
            count = 0
            for j in range(cells.shape[1]):
                if cells[row, j] == here:
                    count += 1
            out[k, n_actions] = count / cells.shape[1]
        if not search:
            continue
        base = n_actions + 1
        for j in range(n_cells):
            ages[j] = min(clock[row] - seen[row, j], stale_cap) / stale_cap
            weights[j] = boxes[row, j]
        reach = sight[row % sight.shape[0]]
        for e in range(dr.shape[0]):  # the current view overrides the memory: seen now
            vr, vc = r + dr[e], c + dc[e]
            if max(abs(dr[e]), abs(dc[e])) <= reach and 0 <= vr < grid and 0 <= vc < grid:
                ages[vr * grid + vc] = 0.0
                weights[vr * grid + vc] = obs[k, e]
        for direction in range(4):
            count = 0
            for j in range(n_cells):
                jr, jc = j // grid, j % grid
                if direction == 0:
                    inside = jr < r
                elif direction == 1:
                    inside = jr > r
                elif direction == 2:
                    inside = jc < c
                else:
                    inside = jc > c
                terms[j] = ages[j] * (1.0 if inside else 0.0)
                count += 1 if inside else 0
            total = _pairwise_sum(terms, n_cells)
            out[k, base + direction] = total / max(count, 1) if count > 0 else 0.0
        # numpy's argmin over distances, cells without a remembered box at int64 max:
        # the first nearest box, or cell 0 when there is none (then no box block)
        best, best_dist = 0, FAR
        for j in range(n_cells):
            if weights[j] > 0:
                dist = int(abs(j // grid - r) + abs(j % grid - c))
                if dist < best_dist:
                    best, best_dist = j, dist
        if weights[best] > 0:
            out[k, base + 4] = (best // grid - r) / scale
            out[k, base + 5] = (best % grid - c) / scale
            out[k, base + 6] = weights[best] / heavy


@njit(cache=True)
def push_kernel(
    obs: np.ndarray,
    actions: np.ndarray,
    rows: np.ndarray,
    last: np.ndarray,
    cells: np.ndarray,
    pos: np.ndarray,
    clock: np.ndarray,
    seen: np.ndarray,
    boxes: np.ndarray,
    grid: int,
    dr: np.ndarray,
    dc: np.ndarray,
    sight: np.ndarray,
    visits: bool,
    search: bool,
) -> None:
    """``Memory.push`` for distinct ``rows``: the last action, the ring of recent cells
    (with ``visits``), and (with ``search``) the cells in view recorded as seen now with
    their boxes (the observation's first channel) before the clock ticks. In view: the
    window entries within the sight of the row's robot, ``sight[row % N]``."""
    scale = max(grid - 1, 1)
    for k in range(obs.shape[0]):
        row = rows[k]
        last[row] = actions[k]
        r, c = _own_cell(obs, k, scale)
        if visits:
            cells[row, pos[row]] = r * grid + c
            pos[row] = (pos[row] + 1) % cells.shape[1]
        if search:
            reach = sight[row % sight.shape[0]]
            for e in range(dr.shape[0]):
                vr, vc = r + dr[e], c + dc[e]
                if max(abs(dr[e]), abs(dc[e])) <= reach and 0 <= vr < grid and 0 <= vc < grid:
                    seen[row, vr * grid + vc] = clock[row]
                    boxes[row, vr * grid + vc] = obs[k, e]
            clock[row] += 1
