"""The strict closed-shell check of mesh tools, and the repair that makes solids pass it.

Tools that test closure by shared edges (a mesh library's watertight test, CityJSON validators)
weld vertices closer than a tolerance and then require every edge to be used by exactly two faces,
once in each direction. A face edge that meets the middle of another face's edge (a T-junction:
the same line cut into pieces on one side only) fails that test although no gap is seen.
`shell_check` counts what fails; `conform_rings` inserts into every face edge the vertices that lie
on it, so that each edge is shared by exactly two faces (building_solid.watertight applies it to
every solid, so the OBJ, CityJSON and GeoPackage written from its surfaces pass alike).
"""
from __future__ import annotations

from dataclasses import dataclass
from itertools import chain
from typing import List, Sequence, Tuple

import numpy as np
from scipy.spatial import cKDTree

from .plan_partition import linked_groups, split_at

WELD_M = 1e-3   # vertices closer than this are one (the strict check's and CityJSON's millimetre)


@dataclass(frozen=True)
class ShellCheck:
    """Edge counts of one shell after welding its vertices (undirected edges)."""
    edges: int                 # distinct edges
    open_edges: int            # used by one face only
    t_junctions: int           # open edges with another vertex on them (the rest of a T)
    non_manifold_edges: int    # used by more than two faces
    misoriented_edges: int     # used twice in the same direction
    degenerate_rings: int      # rings with fewer than 3 distinct vertices once welded

    @property
    def closed(self) -> bool:
        return self.edges > 0 and not (self.open_edges or self.non_manifold_edges or self.misoriented_edges
                                       or self.degenerate_rings)

    def problems(self) -> List[str]:
        names = (("open_edges", "open edges"), ("t_junctions", "T-junctions"),
                 ("non_manifold_edges", "non-manifold edges"), ("misoriented_edges", "misoriented edges"),
                 ("degenerate_rings", "degenerate rings"))
        return [f"{getattr(self, k)} {text}" for k, text in names if getattr(self, k)] or \
            ([] if self.edges else ["no faces"])


def _rings_of(faces) -> List[np.ndarray]:
    """Every ring of the faces: Surfaces (ring and holes), (M, 3) arrays or (T, 3, 3) triangles."""
    rings = []
    for f in faces:
        if hasattr(f, "ring"):
            rings += [f.ring] + list(f.holes)
        else:
            a = np.asarray(f, dtype=np.float64)
            rings += list(a) if a.ndim == 3 else [a]
    return [np.asarray(r, dtype=np.float64).reshape(-1, 3) for r in rings]


def weld_vertices(xyz: np.ndarray, tolerance_m: float = WELD_M) -> Tuple[np.ndarray, np.ndarray]:
    """Points within tolerance_m of each other (transitively) as one: the first point of each group
    (so copies of one point keep their exact coordinates) and each point's group id. By distance: a
    grid would keep two points a hair apart across a cell border."""
    n = len(xyz)
    close = cKDTree(xyz).query_pairs(tolerance_m, output_type="ndarray") if n else np.zeros((0, 2), np.int64)
    first, group = linked_groups(n, close)
    return xyz[first], group


def _ring_edges(ids: np.ndarray, lengths: np.ndarray) -> np.ndarray:
    """(E, 2) consecutive vertex ids of rings laid end to end (closing edges included), collapsed
    edges (both ends one vertex) dropped."""
    nxt = np.arange(1, len(ids) + 1)
    ends = np.cumsum(lengths)
    nxt[ends - 1] = ends - lengths
    e = np.stack([ids, ids[nxt]], axis=1)
    return e[e[:, 0] != e[:, 1]]


def _points_on_segments(xyz: np.ndarray, a: np.ndarray, b: np.ndarray, ends: np.ndarray,
                        tolerance_m: float) -> Tuple[np.ndarray, np.ndarray]:
    """(segment, point) pairs with the point strictly inside segment a->b within tolerance_m; ends
    (S, 2) are the segments' own end ids (never reported). Candidates from a k-d tree ball around
    each segment's middle, so the test is not all points against all segments."""
    if len(a) == 0 or len(xyz) == 0:
        return np.zeros(0, np.int64), np.zeros(0, np.int64)
    d = b - a
    length = np.linalg.norm(d, axis=1)
    near = cKDTree(xyz).query_ball_point((a + b) / 2.0, length / 2.0 + tolerance_m)
    counts = np.fromiter(map(len, near), np.int64, len(near))   # (the lists read in C, not one array each)
    seg = np.repeat(np.arange(len(a)), counts)
    pt = np.fromiter(chain.from_iterable(near), np.int64, int(counts.sum()))
    t = np.einsum("ij,ij->i", xyz[pt] - a[seg], d[seg]) / np.maximum(length[seg] ** 2, 1e-300)
    off = np.linalg.norm(xyz[pt] - (a[seg] + t[:, None] * d[seg]), axis=1)
    along = t * length[seg]
    on = ((along > tolerance_m) & (along < length[seg] - tolerance_m) & (off <= tolerance_m)
          & (pt != ends[seg, 0]) & (pt != ends[seg, 1]))
    return seg[on], pt[on]


def shell_check(faces, weld_m: float = WELD_M) -> ShellCheck:
    """The strict closed-shell check of one solid's faces (Surfaces, rings or triangles): vertices
    welded at weld_m, every edge used by exactly two faces, once in each direction."""
    rings = _rings_of(faces)
    if not rings:
        return ShellCheck(0, 0, 0, 0, 0, 0)
    lengths = np.array([len(r) for r in rings])
    xyz, ids = weld_vertices(np.concatenate(rings), weld_m)
    ring_of = np.repeat(np.arange(len(rings)), lengths)
    n = len(xyz)
    distinct = np.bincount(np.unique(ring_of * n + ids) // n, minlength=len(rings))
    e = _ring_edges(ids, lengths)
    key = np.minimum(e[:, 0], e[:, 1]) * n + np.maximum(e[:, 0], e[:, 1])
    forward = e[:, 0] < e[:, 1]
    keys, inverse, uses = np.unique(key, return_inverse=True, return_counts=True)
    inverse = inverse.reshape(-1)
    fwd_uses = np.bincount(inverse, weights=forward, minlength=len(keys))
    open_ = np.flatnonzero(uses == 1)
    u, v = keys[open_] // n, keys[open_] % n
    seg, _ = _points_on_segments(xyz, xyz[u], xyz[v], np.stack([u, v], axis=1), weld_m)
    return ShellCheck(edges=len(keys), open_edges=len(open_), t_junctions=len(np.unique(seg)),
                      non_manifold_edges=int(np.sum(uses > 2)),
                      misoriented_edges=int(np.sum((uses == 2) & (fwd_uses != 1))),
                      degenerate_rings=int(np.sum(distinct < 3)))


def conform_rings(rings: Sequence[np.ndarray], tolerance_m: float = WELD_M) -> List[np.ndarray]:
    """The rings with every vertex of any ring that lies on one of their edges (within tolerance_m,
    not at its ends) inserted into that edge, in order along it: a vertex added on an edge keeps a
    polygon's shape and plane (to tolerance_m), and the edge is then cut where its neighbour's is.
    Vertices within tolerance_m of each other are one point afterwards, a ring's repeated vertices
    (an edge shorter than that) one vertex, and a ring narrower than that is returned empty."""
    rings = [np.asarray(r, dtype=np.float64).reshape(-1, 3) for r in rings]
    if not rings:
        return []
    lengths = np.array([len(r) for r in rings])
    allc = np.concatenate(rings)
    xyz, ids = weld_vertices(allc, tolerance_m)
    start = np.cumsum(lengths) - lengths
    nxt = np.arange(1, len(ids) + 1)
    nxt[start + lengths - 1] = start
    a, b = ids, ids[nxt]
    seg, pt = _points_on_segments(xyz, xyz[a], xyz[b], np.stack([a, b], axis=1), tolerance_m)
    # (a ring's own vertex on one of its edges is a pinch of that polygon, not a neighbour's corner)
    ring_of = np.repeat(np.arange(len(rings)), lengths)
    n = len(xyz)
    other = ~np.isin(ring_of[seg] * n + pt, ring_of * n + ids)
    seg, pt = seg[other], pt[other]
    welded = xyz[ids]
    # Each ring vertex k is followed by the points found on edge k, sorted along it: one sort of
    # (edge, position along it) over all rings at once.
    d = welded[nxt[seg]] - welded[seg]
    t = np.einsum("ij,ij->i", xyz[pt] - welded[seg], d) / np.maximum(np.einsum("ij,ij->i", d, d), 1e-300)
    slot = np.concatenate([np.arange(len(ids)), seg])
    order = np.lexsort((np.concatenate([np.zeros(len(ids)), np.clip(t, 1e-9, 1.0)]), slot))
    out = np.concatenate([welded, xyz[pt]])[order]   # the neighbour's very point: within tolerance_m of the edge
    ring = ring_of[slot[order]]
    # Repeated vertices (an edge shorter than tolerance_m, welded away) once: each vertex against the
    # one before it in its ring.
    size = np.bincount(ring, minlength=len(rings))
    first = np.cumsum(size) - size
    prev = np.arange(len(out)) - 1
    prev[first] = first + size - 1
    keep = ~np.all(out == out[prev], axis=1)
    keep[first[np.bincount(ring[keep], minlength=len(rings)) == 0]] = True   # (all one point: keep one)
    out, ring = out[keep], ring[keep]
    pieces = split_at(out, np.cumsum(np.bincount(ring, minlength=len(rings)))[:-1])
    # A ring narrower than tolerance_m (a sliver wall beside a plan edge shorter than that, welded
    # flat) is no face: its edges would be used a third time. Returned empty.
    thin = _ring_widths_m(out, ring, len(rings)) <= tolerance_m
    return [out[:0] if t else p for p, t in zip(pieces, thin.tolist())]


def _ring_widths_m(xyz: np.ndarray, ring: np.ndarray, n_rings: int) -> np.ndarray:
    """Twice each ring's area over its bounding-box diagonal: about its width, 0 when it folds onto a
    line. xyz: the rings laid end to end, ring: each vertex's ring (all rings non-empty)."""
    size = np.bincount(ring, minlength=n_rings)
    first = np.cumsum(size) - size
    q = xyz - xyz[first][ring]            # from each ring's first vertex: no cancellation at map offsets
    nxt = np.arange(1, len(q) + 1)
    nxt[first + size - 1] = first
    area = 0.5 * np.linalg.norm(np.add.reduceat(np.cross(q, q[nxt]), first, axis=0), axis=1)
    diagonal = np.linalg.norm(np.maximum.reduceat(q, first, axis=0) - np.minimum.reduceat(q, first, axis=0), axis=1)
    return 2.0 * area / np.maximum(diagonal, 1e-300)


__all__ = ["WELD_M", "ShellCheck", "shell_check", "conform_rings", "weld_vertices"]
