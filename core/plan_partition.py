"""A building's plan view split into roof faces that share their vertices (a planar graph).

Solids are only closed when neighbouring faces use the very same vertices along a shared edge,
so faces are welded into one vertex table and every vertex lying on another face's edge is
inserted into that edge (no T-junctions).
"""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Dict, List, Optional, Sequence, Tuple

import numpy as np
from scipy.spatial import cKDTree
from shapely.geometry import Polygon

from .errors import RoofReconError
from .polygon_triangulation import signed_area


@dataclass
class PlanPartition:
    xy: np.ndarray                   # (V, 2) plan vertices
    rings: List[List[np.ndarray]]    # per face: exterior (counter-clockwise) then holes (clockwise)
    labels: List[int]                # per face: what it belongs to (a primitive, a roof level)
    # directed_edges() once per partition: building a solid asks for them several times.
    _edges: Optional[Tuple[np.ndarray, np.ndarray, np.ndarray]] = field(default=None, init=False, repr=False,
                                                                        compare=False)

    def face_polygon(self, f: int) -> Polygon:
        r = self.rings[f]
        return Polygon(self.xy[r[0]], [self.xy[h] for h in r[1:]])

    def directed_edges(self) -> Tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(E, 2) vertex pairs with their face on the left, the face of each and its twin edge (-1: outside);
        read-only arrays (a partition's rings are not changed once made)."""
        if self._edges is None:
            self._edges = self._find_directed_edges()
        return self._edges

    def _find_directed_edges(self) -> Tuple[np.ndarray, np.ndarray, np.ndarray]:
        rings = [r for face in self.rings for r in face]
        lengths = np.array([len(r) for r in rings])
        start = np.concatenate(rings)
        edges = np.stack([start, start[next_in_ring(lengths)]], axis=1)
        faces = np.repeat(np.repeat(np.arange(len(self.rings)), [len(face) for face in self.rings]), lengths)
        n = len(self.xy)
        key = edges[:, 0] * n + edges[:, 1]
        twin_key = edges[:, 1] * n + edges[:, 0]
        order = np.argsort(key)
        pos = np.searchsorted(key[order], twin_key)
        pos = np.minimum(pos, len(key) - 1)
        found = key[order][pos] == twin_key
        twin = np.where(found, order[pos], -1)
        for a in (edges, faces, twin):
            a.flags.writeable = False
        return edges, faces, twin


def next_in_ring(lengths: np.ndarray) -> np.ndarray:
    """Index of each vertex's successor in rings of these lengths laid end to end."""
    nxt = np.arange(1, int(lengths.sum()) + 1)
    ends = np.cumsum(lengths)[lengths > 0]
    nxt[ends - 1] = ends - lengths[lengths > 0]
    return nxt


def split_at(a: np.ndarray, cuts: np.ndarray) -> List[np.ndarray]:
    """np.split(a, cuts): views of a between the cut indices, without np.split's overhead per piece
    (a solid splits a few dozen stacks and wall rings)."""
    bounds = [0] + np.asarray(cuts, dtype=np.int64).tolist() + [len(a)]
    return [a[s:e] for s, e in zip(bounds[:-1], bounds[1:])]


def unique_rows(rows: np.ndarray) -> Tuple[np.ndarray, np.ndarray]:
    """Index of the first occurrence of each distinct row, rows in lexicographic order, and each row's
    rank: np.unique(axis=0, return_index=True, return_inverse=True) without its slow structured sort."""
    order = np.lexsort(rows.T[::-1])
    new = np.ones(len(rows), bool)
    new[1:] = np.any(rows[order[1:]] != rows[order[:-1]], axis=1)
    inverse = np.empty(len(rows), np.int64)
    inverse[order] = np.cumsum(new) - 1
    return order[new], inverse


def _clean_ring(ids: np.ndarray) -> np.ndarray:
    ids = ids[ids != np.roll(ids, 1)] if len(ids) > 1 else ids
    return ids


def partition_from_polygons(polygons: Sequence[Polygon], labels: Sequence[int],
                            weld_m: float = 1e-6) -> PlanPartition:
    """Weld polygons that tile a footprint into one partition (shared vertices, no T-junctions)."""
    coords, pieces = [], []
    for poly in polygons:
        rings = [poly.exterior] + list(poly.interiors)
        face = []
        for k, ring in enumerate(rings):
            c = np.asarray(ring.coords)[:-1, :2]
            ccw = signed_area(c) > 0
            if ccw != (k == 0):
                c = c[::-1]
            face.append(len(c))
            coords.append(c)
        pieces.append(face)
    if not coords:
        raise RoofReconError("No faces to build a partition from")
    allc = np.concatenate(coords)
    keys = np.round(allc / weld_m).astype(np.int64)
    first, inverse = unique_rows(keys)
    xy = allc[first]
    rings, labels_out, start = [], [], 0
    for face, label in zip(pieces, labels):
        out = []
        for k, n in enumerate(face):
            ids = _clean_ring(inverse[start:start + n])
            start += n
            if len(ids) >= 3:
                out.append(ids)
            elif k == 0:
                out = []
                break
        if out:
            rings.append(out)
            labels_out.append(label)
    return conform_edges(PlanPartition(xy, rings, labels_out), tolerance_m=max(weld_m * 10, 1e-5))


def split_edges(part: PlanPartition, inserts: Dict[Tuple[int, int], List[int]]) -> PlanPartition:
    """Insert vertices into edges: inserts maps (min id, max id) to vertex ids on that edge."""
    if not inserts:
        return part
    xy = part.xy
    new_rings = []
    for rings in part.rings:
        out = []
        for r in rings:
            seq = []
            ids = r.tolist()
            present = set(ids)
            for a, b in zip(ids, ids[1:] + ids[:1]):
                seq.append(a)
                extra = inserts.get((min(a, b), max(a, b)))
                # A ring never passes twice through a vertex (that would be a self-touching ring).
                extra = [v for v in extra if v not in present] if extra else extra
                if extra:
                    d = xy[b] - xy[a]
                    t = (xy[extra] - xy[a]) @ d / max(float(d @ d), 1e-300)
                    seq.extend(int(extra[i]) for i in np.argsort(t))
            out.append(np.asarray(seq, dtype=np.int64))
        new_rings.append(out)
    return PlanPartition(xy, new_rings, list(part.labels))


def _undirected_edges(part: PlanPartition) -> np.ndarray:
    e, _, _ = part.directed_edges()
    e = np.sort(e, axis=1)
    return e[unique_rows(e)[0]]


def conform_edges(part: PlanPartition, tolerance_m: float = 1e-5) -> PlanPartition:
    """Insert every vertex that lies on an edge (within tolerance_m) into that edge."""
    edges = _undirected_edges(part)
    xy = part.xy
    a, b = xy[edges[:, 0]], xy[edges[:, 1]]
    half = np.linalg.norm(b - a, axis=1) / 2.0
    tree = cKDTree(xy)
    candidates = tree.query_ball_point((a + b) / 2.0, half + tolerance_m)
    inserts: Dict[Tuple[int, int], List[int]] = {}
    for k, (cand, ends) in enumerate(zip(candidates, edges.tolist())):  # loop over edges, a handful of candidates each
        cand = [c for c in cand if c not in ends]
        if not cand:
            continue
        cand = np.asarray(cand, dtype=np.int64)
        d = b[k] - a[k]
        dd = max(float(d @ d), 1e-300)
        t = (xy[cand] - a[k]) @ d / dd
        foot = a[k] + np.outer(t, d)
        dist = np.linalg.norm(xy[cand] - foot, axis=1)
        on = (t > 0) & (t < 1) & (dist <= tolerance_m)
        if on.any():
            inserts[(int(edges[k, 0]), int(edges[k, 1]))] = cand[on].tolist()
    return split_edges(part, inserts)


def add_vertices_on_edges(part: PlanPartition, edge_points: Dict[Tuple[int, int], np.ndarray]) -> PlanPartition:
    """Add new vertices at given (n, 2) positions on edges (min id, max id) of the partition."""
    xy = [part.xy]
    inserts: Dict[Tuple[int, int], List[int]] = {}
    n = len(part.xy)
    for edge, pts in edge_points.items():
        pts = np.asarray(pts, dtype=np.float64).reshape(-1, 2)
        if len(pts) == 0:
            continue
        inserts[edge] = list(range(n, n + len(pts)))
        xy.append(pts)
        n += len(pts)
    if not inserts:
        return part
    grown = PlanPartition(np.concatenate(xy), part.rings, part.labels)
    return split_edges(grown, inserts)


def densify_edges(part: PlanPartition, max_length_m: float, faces: Sequence[int]) -> PlanPartition:
    """Extra vertices so that no edge of the given faces (curved roofs) is longer than max_length_m."""
    e, f, _ = part.directed_edges()
    sel = np.isin(f, np.asarray(list(faces), dtype=np.int64))
    edges = np.sort(e[sel], axis=1)
    edges = edges[unique_rows(edges)[0]]
    points = {}
    for i, j in edges:
        a, b = part.xy[i], part.xy[j]
        n = int(np.ceil(np.linalg.norm(b - a) / max_length_m))
        if n > 1:
            t = np.arange(1, n)[:, None] / n
            points[(int(i), int(j))] = a + t * (b - a)
    return add_vertices_on_edges(part, points)
