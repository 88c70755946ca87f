"""The A* inner loops on a padded, flattened occupancy grid: a numba kernel and a pure-Python
reference that expands nodes in exactly the same order (the tests check they agree).

Conventions shared by both (all in *cell units*, one voxel edge = 1):
- ``occ`` is the grid padded by one occupied voxel on every side, flattened in C order, as
  uint8; a flat index ``u`` has coordinates ``i = u // stride_i``, ``j = (u % stride_i) //
  stride_j``, ``k = u % stride_j``. The padding removes all bounds checks.
- ``offsets[m]`` is the flat step of move ``m`` (26 moves), ``costs[m]`` its length (1, √2
  or √3), and ``swept[m, :swept_n[m]]`` the flat steps of every voxel the move sweeps past,
  target included: the move from ``u`` is allowed iff all of ``u + swept[m, s]`` are free.
  The kernel uses the same rule as bitmasks: ``need[m]`` has bit ``m'`` set for every move
  ``m'`` whose target is swept by ``m``; it reads the 26 neighbours once per expansion into a
  bitmask ``blocked`` and allows ``m`` iff ``blocked & need[m] == 0``. The reference walks
  the ``swept`` lists literally.
- Priority is the tuple ``(f, h, u)``, compared lexicographically: lowest f = g + h first,
  then the node nearer the goal, then the lower flat index. It is a total order on nodes, so
  the expansion order (and the path) is deterministic and the same in both implementations.
"""

from __future__ import annotations

import heapq
import math
import time

import numpy as np

try:  # numba is a declared dependency; without it the kernel still runs, slowly.
    import numba

    _jit = numba.njit(cache=True, nogil=True)
    HAVE_NUMBA = True
except ImportError:  # pragma: no cover - exercised only where numba is missing
    HAVE_NUMBA = False

    def _jit(fn):
        return fn

# Kernel return codes.
BUDGET_SPENT, FOUND, EXHAUSTED, HEAP_FULL = 0, 1, 2, 3
# Node states.
NEW, OPEN, CLOSED = 0, 1, 2

SQRT2 = math.sqrt(2.0)
SQRT3 = math.sqrt(3.0)


@_jit
def octile(di: int, dj: int, dk: int) -> float:
    """Cost of the shortest 26-connected path over |di|, |dj|, |dk| cells with no obstacles."""
    a, b, c = abs(di), abs(dj), abs(dk)
    if a < b:
        a, b = b, a
    if b < c:
        b, c = c, b
    if a < b:
        a, b = b, a
    # a ≥ b ≥ c: c space diagonals, b − c face diagonals, a − b straight steps.
    return SQRT3 * c + SQRT2 * (b - c) + (a - b)


@_jit
def _before(f1: float, h1: float, u1: int, f2: float, h2: float, u2: int) -> bool:
    if f1 != f2:
        return f1 < f2
    if h1 != h2:
        return h1 < h2
    return u1 < u2


@_jit
def _sift_up(heap_node, heap_f, heap_h, pos, at):
    u, f, h = heap_node[at], heap_f[at], heap_h[at]
    while at > 0:
        up = (at - 1) >> 1
        if not _before(f, h, u, heap_f[up], heap_h[up], heap_node[up]):
            break
        heap_node[at], heap_f[at], heap_h[at] = heap_node[up], heap_f[up], heap_h[up]
        pos[heap_node[at]] = at
        at = up
    heap_node[at], heap_f[at], heap_h[at] = u, f, h
    pos[u] = at


@_jit
def _sift_down(heap_node, heap_f, heap_h, pos, size):
    at = 0
    u, f, h = heap_node[0], heap_f[0], heap_h[0]
    while True:
        child = 2 * at + 1
        if child >= size:
            break
        right = child + 1
        if right < size and _before(heap_f[right], heap_h[right], heap_node[right],
                                    heap_f[child], heap_h[child], heap_node[child]):
            child = right
        if not _before(heap_f[child], heap_h[child], heap_node[child], f, h, u):
            break
        heap_node[at], heap_f[at], heap_h[at] = heap_node[child], heap_f[child], heap_h[child]
        pos[heap_node[at]] = at
        at = child
    heap_node[at], heap_f[at], heap_h[at] = u, f, h
    pos[u] = at


@_jit
def push(heap_node, heap_f, heap_h, pos, state, heap_size, v, f, h):
    """Insert ``v`` (state NEW → OPEN) or lower its key (already OPEN)."""
    if state[v] == OPEN:
        at = pos[v]
        heap_f[at], heap_h[at] = f, h
        _sift_up(heap_node, heap_f, heap_h, pos, at)
        return
    at = heap_size[0]
    heap_node[at], heap_f[at], heap_h[at] = v, f, h
    heap_size[0] = at + 1
    state[v] = OPEN
    _sift_up(heap_node, heap_f, heap_h, pos, at)


@_jit
def search_chunk(occ, stride_i, stride_j, goal, offsets, moves, costs, need,
                 g, parent, state, heap_node, heap_f, heap_h, pos, heap_size,
                 budget, counters):
    """Expand up to ``budget`` nodes; resumable (all search state lives in the arrays).

    ``moves[m]`` is move m's (di, dj, dk), so a neighbour's coordinates (for h) come from
    the expanded node's without divisions. ``counters[0]`` accumulates expansions.
    Returns BUDGET_SPENT, FOUND (goal closed), EXHAUSTED (open set empty) or HEAP_FULL (grow
    the heap arrays and call again).
    """
    gi = goal // stride_i
    gj = (goal - gi * stride_i) // stride_j
    gk = goal - gi * stride_i - gj * stride_j
    capacity = heap_node.shape[0]
    n_moves = offsets.shape[0]
    for _ in range(budget):
        size = heap_size[0]
        if size == 0:
            return EXHAUSTED
        if size + n_moves > capacity:
            return HEAP_FULL
        u = heap_node[0]
        size -= 1
        heap_size[0] = size
        if size > 0:
            heap_node[0], heap_f[0], heap_h[0] = heap_node[size], heap_f[size], heap_h[size]
            _sift_down(heap_node, heap_f, heap_h, pos, size)
        state[u] = CLOSED
        counters[0] += 1
        if u == goal:
            return FOUND
        gu = g[u]
        ui = u // stride_i
        uj = (u - ui * stride_i) // stride_j
        uk = u - ui * stride_i - uj * stride_j
        di0, dj0, dk0 = ui - gi, uj - gj, uk - gk
        blocked = np.int64(0)
        for m in range(n_moves):
            if occ[u + offsets[m]]:
                blocked |= np.int64(1) << m
        for m in range(n_moves):
            if blocked & need[m]:
                continue
            v = u + offsets[m]
            if state[v] == CLOSED:
                continue
            ng = gu + costs[m]
            if ng < g[v]:
                g[v] = ng
                parent[v] = u
                h = octile(di0 + moves[m, 0], dj0 + moves[m, 1], dk0 + moves[m, 2])
                push(heap_node, heap_f, heap_h, pos, state, heap_size, v, ng + h, h)
    return BUDGET_SPENT


def search_reference(occ: np.ndarray, stride_i: int, stride_j: int, goal: int,
                     offsets: np.ndarray, costs: np.ndarray, swept: np.ndarray,
                     swept_n: np.ndarray, starts: np.ndarray, start_g: np.ndarray,
                     deadline_s: float = math.inf) -> tuple[int, np.ndarray, np.ndarray, int]:
    """Plain-Python A* (heapq with lazy deletion) with the same moves, rule and tie-breaking.

    Returns (code, g, parent, expansions); code is FOUND, EXHAUSTED or BUDGET_SPENT (deadline).
    """
    occ_l = occ.tolist()
    n = len(occ_l)
    g = [math.inf] * n
    parent = [-1] * n
    closed = bytearray(n)
    gi = goal // stride_i
    gj = (goal - gi * stride_i) // stride_j
    gk = goal - gi * stride_i - gj * stride_j

    octile_py = getattr(octile, "py_func", octile)  # the plain function under numba's jit

    def h_of(v: int) -> float:
        i, r = divmod(v, stride_i)
        j, k = divmod(r, stride_j)
        return float(octile_py(i - gi, j - gj, k - gk))

    moves = [(int(offsets[m]), float(costs[m]), [int(s) for s in swept[m, :swept_n[m]]])
             for m in range(len(offsets))]
    heap: list[tuple[float, float, int]] = []
    for s, gs in zip(starts.tolist(), start_g.tolist(), strict=True):
        if gs < g[s]:
            g[s] = gs
            h = h_of(s)
            heapq.heappush(heap, (gs + h, h, s))
    expansions = 0
    code = EXHAUSTED
    while heap:
        _, _, u = heapq.heappop(heap)
        if closed[u]:
            continue  # a stale entry: u was already expanded with its best g
        closed[u] = 1
        expansions += 1
        if u == goal:
            code = FOUND
            break
        if expansions % 4096 == 0 and time.perf_counter() > deadline_s:
            code = BUDGET_SPENT
            break
        gu = g[u]
        for step, cost, sweep in moves:
            v = u + step
            if closed[v] or any(occ_l[u + s] for s in sweep):
                continue
            ng = gu + cost
            if ng < g[v]:
                g[v] = ng
                parent[v] = u
                h = h_of(v)
                heapq.heappush(heap, (ng + h, h, v))
    return code, np.array(g), np.array(parent, dtype=np.int64), expansions
