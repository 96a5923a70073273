"""Triangulating plan-view polygons with holes (roof faces, floors, walls seen edge-on).

A polygon's rings alone are cut by mapbox earcut (holes bridged, holes touching each other or the
outline handled), its edges then flipped to the constrained Delaunay triangulation of the ring edges
(ear_cut; triangulate_polygons for many polygons at once).
With interior points (curved roofs): a Delaunay triangulation of the ring vertices and the points,
filtered to triangles inside the polygon, checked to contain every ring edge; missing edges get
their midpoints inserted (conforming Delaunay) when the caller allows extra boundary vertices.
"""
from __future__ import annotations

from typing import Dict, List, Optional, Sequence, Tuple

import mapbox_earcut
import numpy as np
from scipy.spatial import Delaunay

from ..errors import RoofReconError

FLAT_AREA_RATIO = 1e-12   # a triangle of less area than this times its extent squared is flat (rounding)
FLIP_MIN_GAIN = 1e-9   # an edge flip must raise the sine of the smallest angle by more (cocircular points never flip back)


def _following(ring: np.ndarray) -> np.ndarray:
    """Each vertex's successor along an open ring: np.roll(ring, -1, axis=0) without its overhead."""
    return np.concatenate([ring[1:], ring[:1]])


def signed_area(ring: np.ndarray) -> float:
    """Shoelace area of an open ring (k, >=2); positive when counter-clockwise."""
    x, y = ring[:, 0] - ring[0, 0], ring[:, 1] - ring[0, 1]  # no cancellation at map offsets
    return 0.5 * float(np.sum(x * _following(y) - _following(x) * y))


def points_in_rings(points: np.ndarray, rings: Sequence[np.ndarray]) -> np.ndarray:
    """Even-odd point-in-polygon test of (n, 2) points against open rings (exterior and holes)."""
    points = np.asarray(points, dtype=np.float64).reshape(-1, 2)
    a = np.concatenate([r[:, :2] for r in rings])
    b = np.concatenate([_following(r[:, :2]) for r in rings])
    inside = np.zeros(len(points), bool)
    if not len(a):
        return inside
    # Points off the rings' bounding box cross no edge or an even number of them: only the others are
    # tested (the margin covers rounding of the crossing abscissa).
    margin = 1e-6 * max(1.0, float(np.abs(a).max()))
    (x0, y0), (x1, y1) = a.min(axis=0) - margin, a.max(axis=0) + margin
    x, y = points[:, 0], points[:, 1]
    near = np.flatnonzero((x >= x0) & (x <= x1) & (y >= y0) & (y <= y1))
    # An edge straddles the points with lo <= y < hi (the test (a_y > y) != (b_y > y)): among points sorted
    # by y a run of them, found by bisection instead of testing every point against every edge.
    lo, hi = np.minimum(a[:, 1], b[:, 1]), np.maximum(a[:, 1], b[:, 1])
    # (coordinates as contiguous columns, gathered once in y order: the same arithmetic, fewer passes)
    ax, ay, bx, by = a[:, 0].copy(), a[:, 1].copy(), b[:, 0].copy(), b[:, 1].copy()
    y_near = y[near]
    order = np.argsort(y_near, kind="stable")
    by_y = near[order]
    ys, xs = y_near[order], x[by_y]
    for start in range(0, len(by_y), 4096):
        py, px = ys[start:start + 4096], xs[start:start + 4096]
        first = np.searchsorted(py, lo, side="left")
        count = np.searchsorted(py, hi, side="left") - first
        ei = np.repeat(np.arange(len(a)), count)
        pi = np.arange(count.sum()) - np.repeat(np.cumsum(count) - count - first, count)
        # Where the straddling edges cross each point's y (only there: few per point).
        x_cross = ax[ei] + (py[pi] - ay[ei]) * (bx[ei] - ax[ei]) / (by[ei] - ay[ei])
        crossings = np.bincount(pi[px[pi] < x_cross], minlength=len(py))
        inside[by_y[start:start + 4096]] = (crossings % 2) == 1
    return inside


def ear_cut(rings: Sequence[np.ndarray]) -> np.ndarray:
    """Triangles (T, 3) of indices into the concatenated open rings (exterior first, then holes;
    either orientation), counter-clockwise, every ring edge kept, no vertex added: mapbox earcut,
    then edges flipped towards the constrained Delaunay triangulation (fewer slivers)."""
    return triangulate_polygons([rings])[1]


def triangulate_polygons(polygons: Sequence[Sequence[np.ndarray]]) -> Tuple[np.ndarray, np.ndarray, np.ndarray]:
    """ear_cut of many polygons, each given as its open rings (k, D>=2; x, y first): one earcut call
    each, the rest vectorised over all of them. Returns (points (n, D): every ring concatenated,
    triangles (T, 3) of indices into them, counter-clockwise in (x, y), and each polygon's number
    of triangles (its triangles are consecutive, in order))."""
    rings_of = [[np.asarray(r, dtype=np.float64) for r in rings] for rings in polygons]
    rings = [r for rs in rings_of for r in rs]
    if not rings:
        return np.zeros((0, 2)), np.zeros((0, 3), np.int64), np.zeros(len(rings_of), np.int64)
    pts = np.concatenate(rings)
    single = np.array([len(rs) == 1 and len(rs[0]) == 3 for rs in rings_of])   # (most surfaces of a model)
    xys, trises, start = [], [], 0
    for rs, one in zip(rings_of, single):   # loop over polygons: one earcut call each, but for triangles
        if one:
            xys.append(rs[0][:, :2])
            trises.append(np.array([[start, start + 1, start + 2]]))
            start += 3
            continue
        xy = np.concatenate([r[:, :2] for r in rs]) if rs else np.zeros((0, 2))
        xy = xy - xy.mean(axis=0) if len(xy) else xy  # no cancellation at map offsets
        ends = np.cumsum([len(r) for r in rs], dtype=np.int64)
        # (the same call in mapbox_earcut 0.12, 1.0 and 2.0: float64 (n, 2) C-contiguous, uint32 ring ends)
        tris = mapbox_earcut.triangulate_float64(np.ascontiguousarray(xy), ends.astype(np.uint32)) if len(xy) >= 3 else []
        xys.append(xy)
        trises.append(np.asarray(tris, np.int64).reshape(-1, 3) + start)
        start += len(xy)
    xy, tris = np.concatenate(xys), np.concatenate(trises)
    counts = np.array([len(t) for t in trises], np.int64)
    area = _triangle_areas(xy, tris)
    # A polygon that is a flat triangle (a wall seen from above) gets none, as earcut gives none.
    flat = np.repeat(single, counts) & (np.abs(area) <= FLAT_AREA_RATIO * np.ptp(xy[tris], axis=1).max(axis=1) ** 2)
    if flat.any():
        counts[single] = ~flat[np.repeat(single, counts)]
        tris, area = tris[~flat], area[~flat]
    if not len(tris):
        return pts, tris, counts
    tris = np.where((area < 0)[:, None], tris[:, [0, 2, 1]], tris)
    sizes = np.array([len(r) for r in rings], np.int64)
    ends = np.cumsum(sizes)
    successor = np.arange(1, len(xy) + 1)
    successor[ends - 1] = ends - sizes                # each ring's last vertex is followed by its first
    # Polygons with a ring edge missing (by index: copies of a point where rings touch count too)
    # get it restored, one by one (a few); those without triangles have no area (walls seen from above).
    n = len(xy)
    keys = np.sort((tris * n + tris[:, [1, 2, 0]]).ravel())
    ring = np.arange(n) * n + successor
    first_point = np.cumsum([0] + [len(x) for x in xys])
    polygon_of = np.repeat(np.arange(len(xys)), np.diff(first_point))
    missing = ~(_contains(keys, ring) | _contains(keys, (ring % n) * n + ring // n)) & (counts[polygon_of] > 0)
    if missing.any():
        split = np.split(tris, np.cumsum(counts)[:-1])   # (counts after the flat triangles went)
        for k in np.unique(polygon_of[missing]):
            lo, hi = first_point[k], first_point[k + 1]
            split[k] = _restore_ring_edges(xy[lo:hi], split[k] - lo) + lo
        tris = np.concatenate(split)
        counts = np.array([len(t) for t in split], np.int64)
    return pts, _flip_to_delaunay(xy, tris, successor), counts


def _contains(sorted_keys: np.ndarray, keys: np.ndarray) -> np.ndarray:
    at = np.minimum(np.searchsorted(sorted_keys, keys), len(sorted_keys) - 1)
    return sorted_keys[at] == keys


def _restore_ring_edges(xy: np.ndarray, tris: np.ndarray) -> np.ndarray:
    """Earcut drops vertices exactly in line with their neighbours (where it filters the ring after
    bridging a hole, or when stuck) and, where rings touch, may run a diagonal through a vertex: each
    vertex inside a triangle edge is put on it, the edge's triangles split in two, so every ring edge
    (shared with a neighbouring face) is made of triangle edges. Rings touching at a point hold
    copies of it: triangles joining two copies have no area and go."""
    _, vid = np.unique(xy, axis=0, return_inverse=True)
    vid = vid.reshape(-1)
    length_tol = 1e-9 * max(float(np.ptp(xy, axis=0).max()), 1e-9)
    for _ in range(len(xy)):   # loop over misplaced vertices: a few in some polygons
        w = vid[tris]
        tris = tris[(w[:, 0] != w[:, 1]) & (w[:, 1] != w[:, 2]) & (w[:, 2] != w[:, 0])]
        a, b = tris.ravel(), tris[:, [1, 2, 0]].ravel()
        d = xy[b] - xy[a]                                    # (E, 2)
        rel = xy[:, None, :] - xy[a][None]                   # (n, E, 2): every vertex against every edge
        length2 = np.einsum("ij,ij->i", d, d)
        along = np.einsum("nej,ej->ne", rel, d) / length2
        off = np.abs(d[:, 0] * rel[..., 1] - d[:, 1] * rel[..., 0]) / np.sqrt(length2)
        inside = (along > 0) & (along < 1) & (off <= length_tol) & (vid[:, None] != vid[a]) & (vid[:, None] != vid[b])
        if not inside.any():
            break
        v, e = np.unravel_index(np.argmax(inside), inside.shape)
        split = np.flatnonzero(((a == a[e]) & (b == b[e])) | ((a == b[e]) & (b == a[e])))
        t, k = split // 3, split % 3
        first, second, third = tris[t, k], tris[t, (k + 1) % 3], tris[t, (k + 2) % 3]
        tris = np.concatenate([np.delete(tris, t, axis=0),
                               np.stack([first, np.full(len(t), v), third], axis=1),
                               np.stack([np.full(len(t), v), second, third], axis=1)])
    return tris


def _flip_to_delaunay(xy: np.ndarray, tris: np.ndarray, successor: np.ndarray, max_rounds: int = 1000) -> np.ndarray:
    """Lawson's flips: an edge shared by two triangles, but a ring edge (i, successor[i]), is flipped
    when the two triangles it would give are counter-clockwise and have a larger smallest angle. Ear
    cutting leaves fans of slivers along collinear runs of vertices (edges split for neighbouring
    faces); flipping maximises the smallest angle, as a constrained Delaunay triangulation of the
    ring edges does. Each round flips, vectorised, edges touching disjoint triangles (the best one
    at least, so the rounds end)."""
    tris = tris.copy()
    n = len(xy)
    for _ in range(max_rounds if len(tris) > 1 else 0):
        # half edge 3t+k runs tris[t, k] -> tris[t, k+1]; the triangle's third vertex is tris[t, k+2]
        a, b, c = tris.ravel(), tris[:, [1, 2, 0]].ravel(), tris[:, [2, 0, 1]].ravel()
        key, back = a * n + b, b * n + a
        order = np.argsort(key)
        at = order[np.minimum(np.searchsorted(key[order], back), len(key) - 1)]
        e = np.flatnonzero((key[at] == back) & (a < b) & (successor[a] != b) & (successor[b] != a))
        if not len(e):
            break
        f = at[e]
        # triangles (a, b, c) and (b, a, d) would become (a, d, c) and (d, b, c)
        pa, pb, pc, pd = xy[a[e]], xy[b[e]], xy[c[e]], xy[c[f]]
        quality = _smallest_angle_sines(np.concatenate([pa, pb, pa, pd]), np.concatenate([pb, pa, pd, pb]),
                                        np.concatenate([pc, pd, pc, pc])).reshape(4, -1)
        gain = np.minimum(quality[2], quality[3]) - np.minimum(quality[0], quality[1])
        # (both new triangles counter-clockwise: a positive sine)
        better = np.flatnonzero((gain > FLIP_MIN_GAIN) & (quality[2:] > FLIP_MIN_GAIN).all(axis=0))
        if not len(better):
            break
        e, f, gain = e[better], f[better], gain[better]
        # an edge flips when it is the best of both its triangles' candidates (ranks: no ties)
        rank = np.empty(len(e), np.int64)
        rank[np.argsort(gain, kind="stable")] = np.arange(len(e))
        t, u = e // 3, f // 3
        best = np.full(len(tris), -1, np.int64)
        np.maximum.at(best, np.concatenate([t, u]), np.concatenate([rank, rank]))
        go = (best[t] == rank) & (best[u] == rank)
        e, t, u, d = e[go], t[go], u[go], c[f[go]]
        tris[t] = np.stack([a[e], d, c[e]], axis=1)
        tris[u] = np.stack([d, b[e], c[e]], axis=1)
        if len(tris) == 2:
            break   # (one polygon of two triangles: their one edge flipped, it would not flip back)
    return tris


def _smallest_angle_sines(p: np.ndarray, q: np.ndarray, r: np.ndarray) -> np.ndarray:
    """Sine of each triangle's smallest angle (at most 60 degrees: the same order as the angles),
    negative when the triangle (p, q, r) is clockwise: twice its area times its shortest edge over
    the product of its edges."""
    twice_area = (q[:, 0] - p[:, 0]) * (r[:, 1] - p[:, 1]) - (q[:, 1] - p[:, 1]) * (r[:, 0] - p[:, 0])
    lengths = np.sqrt(np.stack([((q - p) ** 2).sum(axis=1), ((r - q) ** 2).sum(axis=1), ((p - r) ** 2).sum(axis=1)]))
    return twice_area * lengths.min(axis=0) / np.maximum(lengths.prod(axis=0), 1e-300)


def _ring_edges(rings: List[np.ndarray]) -> np.ndarray:
    edges, start = [], 0
    for r in rings:
        i = np.arange(start, start + len(r))
        edges.append(np.stack([i, _following(i)], axis=1))
        start += len(r)
    return np.concatenate(edges)


def triangulate_polygon(exterior: np.ndarray, holes: Sequence[np.ndarray] = (),
                        interior_points: Optional[np.ndarray] = None,
                        conforming: bool = True, max_rounds: int = 10) -> Tuple[np.ndarray, np.ndarray]:
    """Triangles covering a polygon given as open rings (k, D>=2; x, y first).

    Returns (points (n, D), triangles (T, 3)), triangles counter-clockwise in (x, y). The rings
    alone never get a point added (ear_cut). With interior points and conforming=False no point is
    added on the boundary either (so neighbouring surfaces keep sharing their edges); the interior
    points then only need D columns like the rings.
    """
    rings = [np.asarray(exterior, dtype=np.float64)] + [np.asarray(h, dtype=np.float64) for h in holes]
    if interior_points is None:
        return np.concatenate(rings), ear_cut(rings)
    extra = np.asarray(interior_points, float)
    area = abs(signed_area(rings[0])) - sum(abs(signed_area(h)) for h in rings[1:])
    origin = rings[0][:, :2].mean(axis=0)
    for _ in range(max_rounds):
        pts = np.concatenate(rings + [extra])
        edges = _ring_edges(rings)
        tris = _delaunay_inside(pts[:, :2] - origin, [r[:, :2] - origin for r in rings])
        missing = _missing_edges(edges, tris)
        tri_area = _triangle_areas(pts, tris).sum() if len(tris) else 0.0
        if not missing.any() and abs(tri_area - area) <= 1e-6 * max(area, 1e-9):
            return pts, tris
        if not conforming or not missing.any():
            break
        rings = _insert_midpoints(rings, edges, missing)
    raise RoofReconError("Cannot triangulate polygon with its interior points: a ring edge is missing")


def chain_loops(xy: np.ndarray, edges: Sequence[Tuple[int, int]]) -> Optional[List[List[int]]]:
    """Directed edges (region on their left) chained into closed vertex loops: at a vertex left by
    several edges, the loop turns into the first one clockwise from where it came, so it goes round
    the region's corner there and loops touching at a vertex never cross. None when an edge has no
    successor or two edges the same one (not the boundary of a region)."""
    leaving: Dict[int, List[int]] = {}
    for k, (a, _) in enumerate(edges):
        leaving.setdefault(a, []).append(k)
    nxt = np.full(len(edges), -1)
    for k, (a, b) in enumerate(edges):   # loop over the edges of one face (tens to hundreds)
        out = leaving.get(b, [])
        if not out:
            return None
        back = xy[a] - xy[b]
        d = xy[[edges[m][1] for m in out]] - xy[b]
        turn = np.mod(np.arctan2(back[1], back[0]) - np.arctan2(d[:, 1], d[:, 0]), 2 * np.pi)
        nxt[k] = out[int(np.argmin(np.where(turn <= 0.0, 2 * np.pi, turn)))]
    if len(np.unique(nxt)) != len(nxt):
        return None
    loops, seen = [], np.zeros(len(edges), bool)
    for k in range(len(edges)):
        loop = []
        while not seen[k]:
            seen[k] = True
            loop.append(edges[k][0])
            k = nxt[k]
        if loop:
            loops.append(loop)
    return loops


def _triangle_areas(pts: np.ndarray, tris: np.ndarray) -> np.ndarray:
    a, b, c = (pts[tris[:, k], :2] for k in range(3))
    return 0.5 * ((b[:, 0] - a[:, 0]) * (c[:, 1] - a[:, 1]) - (b[:, 1] - a[:, 1]) * (c[:, 0] - a[:, 0]))


def _delaunay_inside(xy: np.ndarray, rings: List[np.ndarray]) -> np.ndarray:
    try:
        simplices = Delaunay(xy).simplices
    except Exception:
        return np.zeros((0, 3), np.int64)
    areas = _triangle_areas(xy, simplices)
    simplices = np.where((areas < 0)[:, None], simplices[:, [0, 2, 1]], simplices)
    areas = np.abs(areas)
    centroids = xy[simplices].mean(axis=1)
    keep = (areas > FLAT_AREA_RATIO * max(float(np.ptp(xy, axis=0).max()), 1e-9) ** 2) & points_in_rings(centroids, rings)
    return simplices[keep].astype(np.int64)


def _missing_edges(edges: np.ndarray, tris: np.ndarray) -> np.ndarray:
    n = int(edges.max()) + 1 if len(edges) else 1
    if len(tris) == 0:
        return np.ones(len(edges), bool)
    t = np.concatenate([tris[:, [0, 1]], tris[:, [1, 2]], tris[:, [2, 0]]])
    n = max(n, int(t.max()) + 1)
    tkeys = np.minimum(t[:, 0], t[:, 1]) * n + np.maximum(t[:, 0], t[:, 1])
    ekeys = np.minimum(edges[:, 0], edges[:, 1]) * n + np.maximum(edges[:, 0], edges[:, 1])
    return ~np.isin(ekeys, tkeys)


def _insert_midpoints(rings: List[np.ndarray], edges: np.ndarray, missing: np.ndarray) -> List[np.ndarray]:
    out, start = [], 0
    for r in rings:
        miss = missing[start:start + len(r)]
        start += len(r)
        mids = (r + np.roll(r, -1, axis=0)) / 2.0
        pieces = []
        for k in range(len(r)):
            pieces.append(r[k:k + 1])
            if miss[k]:
                pieces.append(mids[k:k + 1])
        out.append(np.concatenate(pieces))
    return out
