"""Compiled ray/triangle-mesh crossings for the virtual rig (numba; used when it is installed).

The mesh's triangles are binned into a uniform grid (`build_grid`: every cell lists the
triangles whose bounding box overlaps it); a segment walks the cells it passes through
(Amanatides & Woo's traversal) and tests their triangles (Möller & Trumbore). `segment_hits`
answers what `MeshIntersector.hits` answers with VTK's `vtkStaticCellLocator`, for many
segments at once and without the GIL: every crossing's distance along the segment and its
triangle, sorted, a crossing closer than `MERGE_MM` to the previous one dropped. Distances
are those of the crossing points stored in single precision, as VTK stores them
(`_as_stored`), so both paths give the same crossings to the last bit but a rare rounding tie.
"""
import math

import numba
import numpy as np

#: Barycentric slack: a segment through a shared edge crosses both triangles (merged below),
#: never neither.
EDGE_SLACK = 1e-10
#: Sorted crossings closer than this to the previous one are the same crossing.
MERGE_MM = 1e-6


@numba.njit(nogil=True, cache=True)
def _cell_range(lo, hi, origin, cell, count):
    first = int(math.floor((lo - origin) / cell))
    last = int(math.floor((hi - origin) / cell))
    return max(first, 0), min(last, count - 1)


@numba.njit(nogil=True, cache=True)
def build_grid(v0, v1, v2, origin, cell, dims):
    """CSR lists of the triangles overlapping each grid cell: ``(offsets, items)``; cell
    (i, j, k) is ``i + dims[0]·(j + dims[1]·k)``."""
    nx, ny, nz = dims[0], dims[1], dims[2]
    counts = np.zeros(nx * ny * nz + 1, np.int64)
    ranges = np.empty((v0.shape[0], 6), np.int64)
    pad = cell * 1e-6
    for t in range(v0.shape[0]):
        for a in range(3):
            lo = min(v0[t, a], v1[t, a], v2[t, a]) - pad
            hi = max(v0[t, a], v1[t, a], v2[t, a]) + pad
            first, last = _cell_range(lo, hi, origin[a], cell, dims[a])
            ranges[t, 2 * a], ranges[t, 2 * a + 1] = first, last
        for k in range(ranges[t, 4], ranges[t, 5] + 1):
            for j in range(ranges[t, 2], ranges[t, 3] + 1):
                for i in range(ranges[t, 0], ranges[t, 1] + 1):
                    counts[i + nx * (j + ny * k) + 1] += 1
    offsets = np.cumsum(counts)
    items = np.empty(offsets[-1], np.int64)
    fill = offsets[:-1].copy()
    for t in range(v0.shape[0]):
        for k in range(ranges[t, 4], ranges[t, 5] + 1):
            for j in range(ranges[t, 2], ranges[t, 3] + 1):
                for i in range(ranges[t, 0], ranges[t, 1] + 1):
                    c = i + nx * (j + ny * k)
                    items[fill[c]] = t
                    fill[c] += 1
    return offsets, items


@numba.njit(nogil=True, cache=True)
def _crossing(o0, o1, o2, d0, d1, d2, t, v0, e1, e2):
    """Distance along the ray to triangle ``t`` (nan: missed)."""
    a0, a1, a2 = e1[t, 0], e1[t, 1], e1[t, 2]
    b0, b1, b2 = e2[t, 0], e2[t, 1], e2[t, 2]
    p0, p1, p2 = d1 * b2 - d2 * b1, d2 * b0 - d0 * b2, d0 * b1 - d1 * b0
    det = a0 * p0 + a1 * p1 + a2 * p2
    if det == 0.0:
        return math.nan
    inv = 1.0 / det
    s0, s1, s2 = o0 - v0[t, 0], o1 - v0[t, 1], o2 - v0[t, 2]
    u = (s0 * p0 + s1 * p1 + s2 * p2) * inv
    if u < -EDGE_SLACK or u > 1.0 + EDGE_SLACK:
        return math.nan
    q0, q1, q2 = s1 * a2 - s2 * a1, s2 * a0 - s0 * a2, s0 * a1 - s1 * a0
    v = (d0 * q0 + d1 * q1 + d2 * q2) * inv
    if v < -EDGE_SLACK or u + v > 1.0 + EDGE_SLACK:
        return math.nan
    return (b0 * q0 + b1 * q1 + b2 * q2) * inv


@numba.njit(nogil=True, cache=True)
def _as_stored(o0, o1, o2, d0, d1, d2, s):
    """The distance ``s`` as VTK reports it: the crossing point stored in single precision
    (`vtkPoints`' default type), measured back along the ray."""
    x0 = np.float64(np.float32(o0 + s * d0))
    x1 = np.float64(np.float32(o1 + s * d1))
    x2 = np.float64(np.float32(o2 + s * d2))
    return (x0 - o0) * d0 + (x1 - o1) * d1 + (x2 - o2) * d2


#: `_walk`'s answers besides a count: more crossings than fit; the segment lies in a face.
OVERFLOW, IN_A_FACE = -1, -2


@numba.njit(nogil=True, cache=True)
def _normal(e1, e2, t):
    """Triangle ``t``'s normal e1 × e2 (not normalised; outward on an outward-wound mesh)."""
    return (e1[t, 1] * e2[t, 2] - e1[t, 2] * e2[t, 1], e1[t, 2] * e2[t, 0] - e1[t, 0] * e2[t, 2],
            e1[t, 0] * e2[t, 1] - e1[t, 1] * e2[t, 0])


@numba.njit(nogil=True, cache=True)
def _walk(o0, o1, o2, d0, d1, d2, length, v0, e1, e2, grid_origin, cell, dims, offsets,
          items, first_only, plane_tolerance, found_s, found_id):
    """The crossings of one segment (each triangle once, unsorted) into ``found_s`` and
    ``found_id``: their number, `OVERFLOW` when more than fit, or — with ``plane_tolerance``
    ≥ 0 — `IN_A_FACE` when the segment runs within that distance in the plane of a triangle
    it passes (its points there are on the surface)."""
    nx, ny = dims[0], dims[1]
    # clip the segment to the grid's box (slabs)
    t_in, t_out = 0.0, length
    for a in range(3):
        o = o0 if a == 0 else (o1 if a == 1 else o2)
        d = d0 if a == 0 else (d1 if a == 1 else d2)
        lo = grid_origin[a]
        hi = grid_origin[a] + dims[a] * cell
        if d == 0.0:
            if o < lo or o > hi:
                return 0
        else:
            ta, tb = (lo - o) / d, (hi - o) / d
            if ta > tb:
                ta, tb = tb, ta
            t_in, t_out = max(t_in, ta), min(t_out, tb)
    if t_in > t_out:
        return 0
    # the starting cell and the walk's state per axis
    index = np.empty(3, np.int64)
    step = np.empty(3, np.int64)
    t_max = np.empty(3)
    t_delta = np.empty(3)
    for a in range(3):
        o = o0 if a == 0 else (o1 if a == 1 else o2)
        d = d0 if a == 0 else (d1 if a == 1 else d2)
        i = int(math.floor((o + t_in * d - grid_origin[a]) / cell))
        i = min(max(i, 0), dims[a] - 1)
        index[a] = i
        if d > 0.0:
            step[a], t_max[a], t_delta[a] = 1, (grid_origin[a] + (i + 1) * cell - o) / d, cell / d
        elif d < 0.0:
            step[a], t_max[a], t_delta[a] = -1, (grid_origin[a] + i * cell - o) / d, -cell / d
        else:
            step[a], t_max[a], t_delta[a] = 0, math.inf, math.inf
    n_found = 0
    best = math.inf
    while True:
        c = index[0] + nx * (index[1] + ny * index[2])
        for k in range(offsets[c], offsets[c + 1]):
            t = items[k]
            if plane_tolerance >= 0.0:
                n0, n1, n2 = _normal(e1, e2, t)
                norm = math.sqrt(n0 * n0 + n1 * n1 + n2 * n2)
                if norm > 0.0 and abs(n0 * d0 + n1 * d1 + n2 * d2) <= 1e-12 * norm and abs(
                        n0 * (o0 - v0[t, 0]) + n1 * (o1 - v0[t, 1])
                        + n2 * (o2 - v0[t, 2])) <= plane_tolerance * norm:
                    return IN_A_FACE
            s = _crossing(o0, o1, o2, d0, d1, d2, t, v0, e1, e2)
            if not (s >= 0.0 and s <= length):
                continue
            known = False
            for m in range(n_found):
                if found_id[m] == t:
                    known = True
                    break
            if known:
                continue
            if n_found == found_s.shape[0]:
                return OVERFLOW
            found_s[n_found], found_id[n_found] = s, t
            n_found += 1
            best = min(best, s)
        a = 0
        if t_max[1] < t_max[a]:
            a = 1
        if t_max[2] < t_max[a]:
            a = 2
        t_next = t_max[a]
        if t_next > t_out or (first_only and best <= t_next):
            return n_found
        index[a] += step[a]
        if index[a] < 0 or index[a] >= dims[a]:
            return n_found
        t_max[a] += t_delta[a]


@numba.njit(nogil=True, cache=True)
def _sort(found_s, other, n):
    """Insertion sort of the first ``n`` crossings by distance (a handful per ray)."""
    for m in range(1, n):
        s, t = found_s[m], other[m]
        j = m - 1
        while j >= 0 and found_s[j] > s:
            found_s[j + 1], other[j + 1] = found_s[j], other[j]
            j -= 1
        found_s[j + 1], other[j + 1] = s, t


@numba.njit(nogil=True, cache=True)
def segment_hits(origins, directions, lengths, v0, e1, e2, grid_origin, cell, dims,
                 offsets, items, first_only, out_s, out_ids, out_count):
    """Crossings of segments ``origins[i] + s·directions[i]``, 0 ≤ s ≤ ``lengths[i]``
    (unit directions) with the mesh.

    Up to ``out_s.shape[1]`` sorted, merged crossings per segment go to ``out_s`` and
    ``out_ids``; ``out_count[i]`` is their number, or −1 where the buffer was too small.
    ``first_only``: only the nearest crossing (the walk stops once no nearer one can come).
    """
    capacity = out_s.shape[1]
    found_s = np.empty(4 * capacity + 8)
    found_id = np.empty(4 * capacity + 8, np.int64)
    for r in range(origins.shape[0]):
        o0, o1, o2 = origins[r, 0], origins[r, 1], origins[r, 2]
        d0, d1, d2 = directions[r, 0], directions[r, 1], directions[r, 2]
        n_found = _walk(o0, o1, o2, d0, d1, d2, lengths[r], v0, e1, e2, grid_origin, cell,
                        dims, offsets, items, first_only, -1.0, found_s, found_id)
        if n_found < 0:
            out_count[r] = -1
            continue
        for m in range(n_found):
            found_s[m] = _as_stored(o0, o1, o2, d0, d1, d2, found_s[m])
        _sort(found_s, found_id, n_found)
        kept = 0
        overflow = False
        for m in range(n_found):
            if m > 0 and not (found_s[m] - found_s[m - 1] > MERGE_MM):
                continue
            if first_only and kept == 1:
                break
            if kept == capacity:
                overflow = True
                break
            out_s[r, kept], out_ids[r, kept] = found_s[m], found_id[m]
            kept += 1
        out_count[r] = -1 if overflow else kept


@numba.njit(nogil=True, cache=True)
def row_occupancy(origins, direction, first, step, count, v0, e1, e2, grid_origin, cell,
                  dims, offsets, items, tolerance, out, unknown):
    """Inside (True) or outside of the points ``origins[r] + (first + i·step)·direction``,
    i < ``count``, of a closed mesh whose triangles are wound outward (e1 × e2 points out).

    The crossings of each row from ``origins[r]`` (outside the mesh) count +1 where it enters
    and −1 where it leaves; crossings of one sign within ``tolerance`` of the previous one of
    that sign are one crossing (a shared edge or vertex), and a touch (+1 and −1 at one
    place) cancels. A point is inside where the crossings before it sum to more than 0.
    ``unknown[r]``: row r is not decided — it crossed more triangles than the buffer holds,
    a point of it lies on a crossing, or it runs in the plane of a face (points on the
    surface, for which the caller asks the signed distance)."""
    d0, d1, d2 = direction[0], direction[1], direction[2]
    length = first + step * count
    found_s = np.empty(256)
    found_id = np.empty(256, np.int64)
    sign = np.empty(256, np.int64)
    for r in range(origins.shape[0]):
        for i in range(count):
            out[r, i] = False
        n_found = _walk(origins[r, 0], origins[r, 1], origins[r, 2], d0, d1, d2, length, v0,
                        e1, e2, grid_origin, cell, dims, offsets, items, False, tolerance,
                        found_s, found_id)
        unknown[r] = n_found < 0
        if n_found <= 0:
            continue
        for m in range(n_found):
            n0, n1, n2 = _normal(e1, e2, found_id[m])
            sign[m] = 1 if n0 * d0 + n1 * d1 + n2 * d2 < 0 else -1
        _sort(found_s, sign, n_found)
        depth, m = 0, 0
        last_in, last_out = -math.inf, -math.inf
        for i in range(count):
            x = first + i * step
            while m < n_found and found_s[m] < x:
                if sign[m] > 0:
                    if found_s[m] - last_in > tolerance:
                        depth += 1
                    last_in = found_s[m]
                else:
                    if found_s[m] - last_out > tolerance:
                        depth -= 1
                    last_out = found_s[m]
                m += 1
            # sorted: only the crossings either side of x can be on it (x on the surface)
            if (m < n_found and found_s[m] - x <= tolerance) or (
                    m > 0 and x - found_s[m - 1] <= tolerance):
                unknown[r] = True
            out[r, i] = depth > 0
