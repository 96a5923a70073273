"""A building's plan view split into roof faces that share their vertices (a planar graph).

Solids are only closed when neighbouring faces use the very same vertices along a shared edge,
so faces are welded into one vertex table and every vertex lying on another face's edge is
inserted into that edge (no T-junctions).
"""
from __future__ import annotations

from collections import Counter
from dataclasses import dataclass, field
from typing import Dict, List, Optional, Sequence, Tuple

import numpy as np
from scipy.spatial import cKDTree
from shapely.geometry import Point, Polygon

from ..alpha_shape import unique_rows
from ..errors import RoofReconError
from .triangulation import chain_loops, signed_area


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


def linked_groups(n: int, pairs: np.ndarray) -> Tuple[np.ndarray, np.ndarray]:
    """Groups of n points linked (transitively) by the (P, 2) index pairs: each group's first (lowest)
    point, ascending, and each point's group, groups numbered in the order of their first point (as
    scipy's connected_components numbers them). Welding links only the copies of a vertex, a few
    points each: labels pushed to their lowest neighbour converge in a couple of passes, several
    times quicker than building a sparse graph per solid."""
    label = np.arange(n)
    if len(pairs):
        a, b = pairs[:, 0], pairs[:, 1]
        while True:
            low = np.minimum(label[a], label[b])
            new = label.copy()
            np.minimum.at(new, a, low)
            np.minimum.at(new, b, low)
            new = new[new]                          # a label's own label: chains shorten by half
            if np.array_equal(new, label):
                break
            label = new
        # (at rest every point carries its group's lowest point, which carries itself)
    first, group = np.unique(label, return_inverse=True)
    return first, group.reshape(-1)


def _weld_points(xy: np.ndarray, tolerance_m: float) -> Tuple[np.ndarray, np.ndarray]:
    """Points within tolerance_m of each other (transitively) as one: the first of each group, and
    each point's group (numbered in the order of their first point)."""
    first, group = linked_groups(len(xy), cKDTree(xy).query_pairs(tolerance_m, output_type="ndarray"))
    return xy[first], group


def _clean_ring(ids: np.ndarray) -> np.ndarray:
    ids = ids[ids != np.roll(ids, 1)] if len(ids) > 1 else ids
    return ids


def partition_from_polygons(polygons: Sequence[Polygon], labels: Sequence[int],
                            weld_m: float = 2e-5) -> PlanPartition:
    """Weld polygons that tile a footprint into one partition (shared vertices, no T-junctions).

    Vertices closer than weld_m become one (by distance: rounding to a grid would keep a pair a hair
    apart across a cell border). Distinct vertices stay over weld_m apart, so the solid's welding of
    its 3D rings (to 1e-5 m) never merges two of them into a degenerate triangle.
    """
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
    xy, inverse = _weld_points(allc, weld_m)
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
    part = conform_edges(PlanPartition(xy, rings, labels_out), tolerance_m=max(weld_m * 10, 1e-5))
    return untangle_faces(part)


def welded_faces(faces: Sequence[Tuple[int, Polygon]]) -> List[Tuple[int, Polygon]]:
    """(label, polygon) faces as the faces of their partition: shared vertices, simple rings."""
    if not faces:
        return []
    part = partition_from_polygons([p for _, p in faces], [k for k, _ in faces])
    return [(label, part.face_polygon(f)) for f, label in enumerate(part.labels)]


def untangle_faces(part: PlanPartition) -> PlanPartition:
    """Simple rings for faces that welding made touch themselves.

    Features closer than the weld tolerance collapse: a vertex a hair off its own face's edge lands on
    it (the ring passes twice through the vertex), and a strip of a face a hair wide between a hole and
    its outline becomes an edge run both ways. Such a face's directed edges are chained anew: an edge
    run both ways cancels, the rest are chained into loops, and loops are cut where they pass a vertex
    twice. Counter-clockwise loops become faces of the same label, clockwise ones their holes.
    """
    rings, labels, changed = [], [], False
    for face, label in zip(part.rings, part.labels):
        if all(len(np.unique(r)) == len(r) for r in face) and not _runs_both_ways(face):
            rings.append(face)
            labels.append(label)
            continue
        loops = _face_loops(part.xy, face)
        if loops is None:                 # not a boundary that can be chained: left as it was
            rings.append(face)
            labels.append(label)
            continue
        changed = True
        rings += loops
        labels += [label] * len(loops)
    return PlanPartition(part.xy, rings, labels) if changed else part


def _face_edges(face: List[np.ndarray]) -> List[Tuple[int, int]]:
    """A face's directed edges (vertex pairs), ring by ring."""
    start = np.concatenate(face)
    return list(map(tuple, np.stack([start, start[next_in_ring(np.array([len(r) for r in face]))]], axis=1).tolist()))


def _runs_both_ways(face: List[np.ndarray]) -> bool:
    fwd = set(_face_edges(face))
    return any((b, a) in fwd for a, b in fwd)


def _face_loops(xy: np.ndarray, face: List[np.ndarray]) -> Optional[List[List[np.ndarray]]]:
    """A face's boundary re-chained into simple loops: [exterior, holes...] per loop that encloses area;
    None when the edges do not chain into loops (edges of another face's shape: nothing to untangle)."""
    pairs = Counter(_face_edges(face))
    for a, b in list(pairs):
        if a < b and (b, a) in pairs:
            both = min(pairs[(a, b)], pairs[(b, a)])
            pairs[(a, b)] -= both
            pairs[(b, a)] -= both
    edges = [e for e, n in pairs.items() for _ in range(n)]
    chained = chain_loops(xy, edges)
    if chained is None:
        return None
    loops = [np.asarray(lp, dtype=np.int64) for loop in chained for lp in _simple_loops(loop) if len(lp) >= 3]
    area = np.array([signed_area(xy[lp]) for lp in loops])
    outer = [lp for lp, a in zip(loops, area) if a > 1e-9]
    holes = [lp for lp, a in zip(loops, area) if a < -1e-9]
    faces: List[List[np.ndarray]] = [[lp] for lp in sorted(outer, key=lambda lp: signed_area(xy[lp]))]
    for h in holes:
        inside = Polygon(xy[h]).representative_point().coords[0]
        host = next((f for f in faces if Polygon(xy[f[0]]).contains(Point(inside))), None)
        if host is None:
            return None
        host.append(h)
    return faces or None


def _simple_loops(loop: List[int]) -> List[List[int]]:
    """A closed vertex sequence cut at every vertex it passes twice (a hole touching its outline is
    chained into the outline's loop there)."""
    out, stack, at = [], [], {}
    for v in loop:
        if v in at:
            k = at[v]
            out.append(stack[k:])
            for w in stack[k + 1:]:
                del at[w]
            del stack[k + 1:]
        else:
            at[v] = len(stack)
            stack.append(v)
    return out + [stack]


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
            for a, b in zip(ids, ids[1:] + ids[:1]):
                seq.append(a)
                extra = inserts.get((min(a, b), max(a, b)))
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
