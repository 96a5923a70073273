"""Triangulating plan-view polygons with holes (roof faces, floors, walls seen edge-on).

No constrained Delaunay library ships with QGIS, so: a Delaunay triangulation of the ring
vertices (plus optional interior points), filtered to triangles inside the polygon, checked to
contain every ring edge; missing edges get their midpoints inserted (conforming Delaunay) when
the caller allows extra boundary vertices; a simple polygon without holes falls back to ear clipping.
"""
from __future__ import annotations

from typing import Dict, List, Optional, Sequence, Tuple

import numpy as np
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components
from scipy.spatial import Delaunay

from ..errors import RoofReconError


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


def ear_clip(ring: np.ndarray) -> np.ndarray:
    """Triangles (T, 3) of indices into a simple open ring without holes (either orientation).

    Each step clips the valid ear with the largest smallest angle, so collinear runs of vertices
    (edges split for neighbouring faces) end up as fans rather than slivers; slivers left over are
    flipped away."""
    pts = np.asarray(ring, dtype=np.float64)[:, :2]
    pts = pts - pts.mean(axis=0)
    idx = np.arange(len(pts))
    if signed_area(pts) < 0:
        idx = idx[::-1]
    tris: List[Tuple[int, int, int]] = []
    scale = max(float(np.ptp(pts, axis=0).max()), 1e-9)
    eps = 1e-12 * scale * scale
    cross, quality = _corners(pts, idx, np.arange(len(idx)))
    while len(idx) > 3:
        convex = np.flatnonzero(cross > eps)
        chosen = _first_empty_ear(pts[idx], convex[np.argsort(-quality[convex])])
        if chosen is None:
            # Only flat or reflex corners left: clip a flat one (a zero-area triangle keeps the edges).
            flat = np.flatnonzero(np.abs(cross) <= eps)
            if not len(flat):
                raise RoofReconError("Cannot triangulate a self-intersecting polygon")
            chosen = int(flat[0])
        m = len(idx)
        tris.append((int(idx[chosen - 1]), int(idx[chosen]), int(idx[(chosen + 1) % m])))
        idx, cross, quality = (np.concatenate([a[:chosen], a[chosen + 1:]]) for a in (idx, cross, quality))
        idx, cross, quality, at = _close_pinch(pts, idx, cross, quality, chosen % (m - 1))
        if len(idx) < 3:
            break
        # Only the two corners beside the clipped one changed.
        near = np.array([(at - 1) % len(idx), at % len(idx)])
        cross[near], quality[near] = _corners(pts, idx, near)
    if len(idx) == 3 and len(np.unique(pts[idx], axis=0)) == 3:
        tris.append(tuple(int(i) for i in idx))
    return _flip_slivers(pts, np.asarray(tris, dtype=np.int64).reshape(-1, 3))


def _close_pinch(pts, idx, cross, quality, at):
    """Where a hole touching another ring was spliced in, the ring passes a point twice: once the loop
    between the two copies is clipped away, the copies meet (keep one), or a spike between them is left
    (a zero-area triangle would use its edge a third time: drop it). at: position after the clip."""
    while len(idx) >= 3:
        m = len(idx)
        a, b = (at - 1) % m, at % m
        if np.array_equal(pts[idx[a]], pts[idx[b]]):
            drop = b
        elif np.array_equal(pts[idx[a - 1]], pts[idx[b]]):
            drop = a                                     # a is a spike tip
        elif np.array_equal(pts[idx[a]], pts[idx[(b + 1) % m]]):
            drop = b
        else:
            break
        idx, cross, quality = (np.concatenate([v[:drop], v[drop + 1:]]) for v in (idx, cross, quality))
        at = drop % (m - 1)
    return idx, cross, quality, at


def _first_empty_ear(ring: np.ndarray, candidates: np.ndarray, batch: int = 8) -> Optional[int]:
    """First candidate corner whose ear holds no other ring vertex, tested a few at a time."""
    x, y = ring[None, :, 0], ring[None, :, 1]
    for start in range(0, len(candidates), batch):
        k = candidates[start:start + batch]
        a, b, c = ring[k - 1], ring[k], ring[(k + 1) % len(ring)]
        # The ear's own corners (and copies of them: bridged holes repeat vertices) do not block it.
        corner = np.zeros((len(k), len(ring)), bool)
        for q in (a, b, c):
            corner |= (x == q[:, :1]) & (y == q[:, 1:])
        inside = _in_triangles(x, y, a, b, c) & ~corner
        empty = ~inside.any(axis=1)
        if empty.any():
            return int(k[np.argmax(empty)])
    return None


def _in_triangles(x: np.ndarray, y: np.ndarray, a: np.ndarray, b: np.ndarray, c: np.ndarray) -> np.ndarray:
    """(K, n): points (x, y) (1, n) inside or on each counter-clockwise triangle a[k] b[k] c[k]."""
    def side(u, v):
        return (v[:, :1] - u[:, :1]) * (y - u[:, 1:]) - (v[:, 1:] - u[:, 1:]) * (x - u[:, :1])
    return (side(a, b) >= 0) & (side(b, c) >= 0) & (side(c, a) >= 0)


def _corners(pts: np.ndarray, idx: np.ndarray, at: np.ndarray) -> Tuple[np.ndarray, np.ndarray]:
    """Turn (cross product) and smallest ear angle at positions `at` of the ring pts[idx]."""
    a, b, c = pts[idx[np.concatenate([at - 1, at, (at + 1) % len(idx)])]].reshape(3, len(at), 2)
    cross = (b[:, 0] - a[:, 0]) * (c[:, 1] - b[:, 1]) - (b[:, 1] - a[:, 1]) * (c[:, 0] - b[:, 0])
    return cross, _smallest_angles(a, b, c)


def _smallest_angles(a: np.ndarray, b: np.ndarray, c: np.ndarray) -> np.ndarray:
    """Smallest interior angle of each triangle (a, b, c), radians."""
    # The three corners in one stack: ear clipping calls this for two triangles at a time.
    p, q, r = np.concatenate([a, b, c]), np.concatenate([b, c, a]), np.concatenate([c, a, b])
    u, v = q - p, r - p
    norm = np.maximum(np.linalg.norm(u, axis=1) * np.linalg.norm(v, axis=1), 1e-300)
    angle = np.arccos(np.clip(np.einsum("ij,ij->i", u, v) / norm, -1.0, 1.0))
    return angle.reshape(3, -1).min(axis=0)


def _flip_slivers(pts: np.ndarray, tris: np.ndarray, ratio: float = 1e-3) -> np.ndarray:
    """Replace each sliver (a, b, c) whose longest edge is c-a by flipping that edge with the
    neighbour (a, c, d): (a, b, d) and (b, c, d), when both are fatter. Outer edges stay."""
    tris = tris.copy()
    stuck = set()
    for _ in range(2 * len(tris)):
        area = _triangle_areas(pts, tris)
        lengths = np.stack([np.linalg.norm(pts[tris[:, (i + 1) % 3]] - pts[tris[:, i]], axis=1)
                            for i in range(3)], axis=1)          # edge i runs from corner i to i + 1
        thin = [int(t) for t in np.flatnonzero(area <= ratio * lengths.max(axis=1) ** 2) if int(t) not in stuck]
        if not thin:
            break
        t = thin[0]
        i = int(np.argmax(lengths[t]))
        c, a, b = tris[t][i], tris[t][(i + 1) % 3], tris[t][(i + 2) % 3]
        flipped = False
        for u in np.flatnonzero(np.any(tris == a, axis=1) & np.any(tris == c, axis=1)):
            row = list(tris[u])
            k = row.index(a)
            if u != t and row[(k + 1) % 3] == c:
                d = row[(k + 2) % 3]
                new = np.array([[a, b, d], [b, c, d]])
                if np.all(_triangle_areas(pts, new) > max(area[t], 0.0)):  # (never fatter than nothing)
                    tris[t], tris[u] = new
                    flipped = True
                break
        if not flipped:
            stuck.add(t)
    return tris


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

    Returns (points (n, D), triangles (T, 3)), triangles counter-clockwise in (x, y). With
    conforming=False no point is added on the boundary (so neighbouring surfaces keep sharing
    their edges); interior_points then only need D columns like the rings.
    """
    rings = [np.asarray(exterior, dtype=np.float64)] + [np.asarray(h, dtype=np.float64) for h in holes]
    extra = np.zeros((0, rings[0].shape[1])) if interior_points is None else np.asarray(interior_points, float)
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
    if interior_points is None:
        pts = np.concatenate(rings)
        loops = _boundary_loops(rings)
        return pts, np.concatenate([lp[ear_clip(pts[lp])] for lp in loops] + [np.zeros((0, 3), np.int64)])
    raise RoofReconError("Cannot triangulate polygon")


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


def _boundary_loops(rings: List[np.ndarray]) -> List[np.ndarray]:
    """The polygon's boundary as loops of indices into the concatenated rings, each a ring ear clipping
    can handle: holes touching the outline or each other are joined where they touch, and each group
    of holes touching nothing else is joined to the rest by a bridge edge from its rightmost vertex to
    a visible vertex (run both ways). Copies of one point in several rings are one vertex."""
    from shapely.geometry import LineString, MultiLineString
    from shapely.prepared import prep

    allc = np.concatenate(rings)
    pts = allc[:, :2]
    _, vid = np.unique(pts, axis=0, return_inverse=True)
    vid = vid.reshape(-1)
    n_v = int(vid.max()) + 1
    first = np.full(n_v, len(pts))
    np.minimum.at(first, vid, np.arange(len(pts)))
    starts = np.cumsum([0] + [len(r) for r in rings])
    edges: List[Tuple[int, int]] = []
    ring_vids = []
    for k in range(len(rings)):
        ids = vid[starts[k]:starts[k + 1]]
        if (signed_area(rings[k]) > 0) != (k == 0):
            ids = ids[::-1]                  # outline counter-clockwise, holes clockwise
        edges += list(zip(ids.tolist(), np.roll(ids, -1).tolist()))
        ring_vids.append(ids)
    # rings touching each other (sharing a vertex) form groups: components of the ring-vertex graph
    ring_of = np.repeat(np.arange(len(rings)), np.diff(starts))
    graph = coo_matrix((np.ones(len(vid)), (ring_of, len(rings) + vid)), shape=(len(rings) + n_v,) * 2)
    group = connected_components(graph, directed=False)[1][:len(rings)]
    plan = [r[:, :2] for r in rings]
    segments = [np.vstack([r, r[:1]]) for r in plan]
    joined = set(np.flatnonzero(group == group[0]).tolist())
    right = np.full(group.max() + 1, -np.inf)
    np.maximum.at(right, group[ring_of], pts[:, 0])
    loose = [g for g in np.argsort(-right, kind="stable") if g != group[0] and np.isfinite(right[g])]
    for g in loose:
        members = np.flatnonzero(group == g).tolist()
        hole_v = np.unique(np.concatenate([ring_vids[k] for k in members]))
        h = int(hole_v[np.argmax(pts[first[hole_v], 0])])
        target_v = np.unique(np.concatenate([ring_vids[k] for k in joined]))
        blocking = prep(MultiLineString(segments))
        a = pts[first[h]]
        for v in target_v[np.argsort(np.linalg.norm(pts[first[target_v]] - a, axis=1), kind="stable")]:
            b = pts[first[v]]
            # The bridge without its ends meets no ring or earlier bridge, and runs inside.
            inner = LineString([a + 1e-9 * (b - a), b - 1e-9 * (b - a)])
            if not blocking.intersects(inner) and points_in_rings(((a + b) / 2.0)[None], plan)[0]:
                break
        else:
            raise RoofReconError("Cannot triangulate polygon: no bridge to a hole")
        edges += [(h, int(v)), (int(v), h)]
        segments.append(np.array([a, b]))
        joined |= set(members)
    loops = chain_loops(pts[first], edges)
    if loops is None:
        raise RoofReconError("Cannot triangulate polygon: its rings do not bound a region")
    return [first[np.asarray(lp)] for lp in loops if len(lp) >= 3]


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
    keep = (areas > 1e-12 * max(float(np.ptp(xy, axis=0).max()), 1e-9) ** 2) & points_in_rings(centroids, rings)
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
