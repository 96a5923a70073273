"""Closed solids from a plan partition: roof faces on top, walls draped down, a floor.

Each face of the partition carries a height function. At every plan vertex the heights of the
faces meeting there and the ground form a vertical stack; a wall piece along an edge spans the
two heights on either side (the ground outside the footprint) and includes every stack level in
between on its vertical sides, so all edges pair up and the solid is closed and consistently
oriented by construction (outer rings counter-clockwise seen from outside).
"""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Callable, Dict, List, Optional, Sequence, Tuple

import numpy as np

from ..alpha_shape import unique_rows
from ..errors import RoofReconError
from .plan_partition import PlanPartition, add_vertices_on_edges, densify_edges, next_in_ring, split_at
from .shell_check import WELD_M, conform_rings, shell_check
from .triangulation import points_in_rings, signed_area, triangulate_polygon, triangulate_polygons

ROOF, WALL, GROUND = "RoofSurface", "WallSurface", "GroundSurface"
HeightFunction = Callable[[np.ndarray], np.ndarray]


@dataclass
class Surface:
    semantic: str                       # RoofSurface, WallSurface or GroundSurface
    ring: np.ndarray                    # (M, 3) outer ring, open, counter-clockwise seen from outside
    holes: List[np.ndarray] = field(default_factory=list)


def _split_crossings(part: PlanPartition, heights: Sequence[HeightFunction], tol_m: float):
    """Insert a vertex where two faces' heights cross along their shared edge (a wall changes side).

    Returns the partition and the crossings found at an end of their edge, as (face, other face, point):
    beside a curved roof's rim, where its height rises steeply, the crossing can be a hair from a
    vertex; a second vertex there would be an edge of no length, so the steeper face takes the other's
    height at that vertex instead (_snap_heights)."""
    edges, faces, twin = part.directed_edges()
    inner = np.flatnonzero((twin >= 0) & (edges[:, 0] < edges[:, 1]))
    f, g = faces[inner], faces[twin[inner]]
    ends = part.xy[edges[inner]]                                          # (E, 2 ends, 2)
    zf, zg = _face_heights(heights, f, ends), _face_heights(heights, g, ends)
    d = zf - zg
    cross = (d[:, 0] * d[:, 1] < 0) & (np.minimum(np.abs(d[:, 0]), np.abs(d[:, 1])) > tol_m)
    if not cross.any():
        return part, []
    at = np.zeros((len(inner), 2))
    pairs = np.stack([f, g], axis=1)[cross]
    for fg in pairs[unique_rows(pairs)[0]]:  # loop over pairs of neighbouring faces
        rows = np.flatnonzero(cross)[np.all(pairs == fg, axis=1)]
        at[rows] = _crossings(ends[rows], heights[fg[0]], heights[fg[1]], d[rows])
    gap = np.linalg.norm(at[:, None, :] - ends, axis=2)                  # (E, 2 ends)
    clear = gap.min(axis=1) > 1e-4
    points = {(int(edges[inner[k], 0]), int(edges[inner[k], 1])): at[k] for k in np.flatnonzero(cross & clear)}
    steep_f = np.abs(zf[:, 1] - zf[:, 0]) >= np.abs(zg[:, 1] - zg[:, 0])
    snaps = [(int(f[k]), int(g[k]), ends[k, int(np.argmin(gap[k]))]) if steep_f[k] else
             (int(g[k]), int(f[k]), ends[k, int(np.argmin(gap[k]))]) for k in np.flatnonzero(cross & ~clear)]
    return (add_vertices_on_edges(part, points) if points else part), snaps


def _snap_heights(heights: Sequence[HeightFunction], snaps) -> List[HeightFunction]:
    """Height functions where face f, at each snapped point exactly, gives its other face's height."""
    out = list(heights)
    for f in {s[0] for s in snaps}:
        at = [(np.asarray(p, dtype=np.float64), g) for face, g, p in snaps if face == f]

        def snapped(xy, own=heights[f], at=at):
            xy = np.asarray(xy, dtype=np.float64).reshape(-1, 2)
            z = np.array(own(xy), dtype=np.float64)
            for p, g in at:
                hit = np.all(xy == p, axis=1)
                if hit.any():
                    z[hit] = heights[g](xy[hit])
            return z
        out[f] = snapped
    return out


def _face_heights(heights: Sequence[HeightFunction], face: np.ndarray, ends: np.ndarray) -> np.ndarray:
    """(E, 2) heights of face[e] at both ends of edge e: one height call per face."""
    z = np.empty(ends.shape[:2])
    for f in np.unique(face):
        rows = face == f
        z[rows] = heights[f](ends[rows].reshape(-1, 2)).reshape(-1, 2)
    return z


def _crossings(ends: np.ndarray, hf: HeightFunction, hg: HeightFunction, d: np.ndarray) -> np.ndarray:
    """Where hf - hg changes sign along segments ends[:, 0] -> ends[:, 1], d: hf - hg at the ends
    (bisection: curved roofs are not linear; all segments of one pair of faces at once)."""
    a, step, d0 = ends[:, 0], ends[:, 1] - ends[:, 0], d[:, 0]
    p = a + (d0 / (d0 - d[:, 1]))[:, None] * step
    bisected = ~(np.abs(hf(p) - hg(p)) < 1e-6)  # planes: the linear estimate is exact
    active = bisected.copy()
    lo, hi = np.zeros(len(a)), np.ones(len(a))
    for _ in range(30):
        rows = np.flatnonzero(active)
        if not len(rows):
            break
        mid = 0.5 * (lo[rows] + hi[rows])
        q = a[rows] + mid[:, None] * step[rows]
        dm = hf(q) - hg(q)
        up = (dm > 0) == (d0[rows] > 0)
        lo[rows] = np.where(up & (dm != 0.0), mid, lo[rows])
        hi[rows] = np.where(~up & (dm != 0.0), mid, hi[rows])
        active[rows[dm == 0.0]] = False
    return np.where(bisected[:, None], a + (0.5 * (lo + hi))[:, None] * step, p)


def _vertex_levels(part: PlanPartition, heights: Sequence[HeightFunction], ground_z: float,
                   min_wall_m: float, z_merge_m: float):
    """Height of every face at each of its vertices, merged per vertex into a stack of levels."""
    rows_v, rows_f, rows_z = [], [], []
    for f, rings in enumerate(part.rings):
        ids = np.unique(np.concatenate(rings))
        z = np.maximum(heights[f](part.xy[ids]), ground_z + min_wall_m)
        if not np.all(np.isfinite(z)):
            raise RoofReconError("Roof height undefined at a face vertex")
        rows_v.append(ids)
        rows_f.append(np.full(len(ids), f))
        rows_z.append(z)
    n = len(part.xy)
    v = np.concatenate(rows_v + [np.arange(n)])
    f = np.concatenate(rows_f + [np.full(n, -1)])
    z = np.concatenate(rows_z + [np.full(n, ground_z)])
    order = np.lexsort((z, v))
    v, f, z = v[order], f[order], z[order]
    new_group = np.ones(len(v), bool)
    new_group[1:] = (v[1:] != v[:-1]) | (np.diff(z) > z_merge_m)
    group = np.cumsum(new_group) - 1
    level_z = np.bincount(group, weights=z) / np.bincount(group)
    has_ground = np.zeros(group[-1] + 1, bool)
    has_ground[group[f < 0]] = True
    level_z[has_ground] = ground_z
    face_z = {(a, b): z for a, b, z in zip(f.tolist(), v.tolist(), level_z[group].tolist()) if a >= 0}
    starts = np.flatnonzero(new_group)
    gv = v[starts]                                   # vertex of each level, sorted
    cut = np.flatnonzero(np.diff(gv)) + 1
    levels = level_z[group[starts]]
    levels = levels[np.lexsort((levels, gv))]        # each vertex's levels sorted, all at once
    stacks: Dict[int, np.ndarray] = dict(zip(gv[np.r_[0, cut]].tolist(), split_at(levels, cut)))
    return face_z, stacks


def _wall_rings(xy, i, j, a_i, a_j, b_i, b_j, stacks) -> List[np.ndarray]:
    """Wall pieces along plan edges i->j, bottom b, top a (outward normal to the right of the edge):
    up the j side through the levels of j's stack in between, down the i side likewise."""
    levels = list(stacks.values())
    lens = np.array([len(s) for s in levels])
    table = np.full((len(xy), lens.max()), np.inf)                        # stacks padded with inf
    table[np.repeat(np.fromiter(stacks, np.int64, len(stacks)), lens),
          np.arange(lens.sum()) - np.repeat(np.cumsum(lens) - lens, lens)] = np.concatenate(levels)
    up_j, down_i = table[j], table[i][:, ::-1]
    n = len(i)
    z = np.column_stack([b_i, b_j, up_j, a_j, a_i, down_i])
    vertex = np.column_stack([i, j] + [j] * up_j.shape[1] + [j, i] + [i] * down_i.shape[1])
    used = np.column_stack([np.ones((n, 2), bool), (up_j > b_j[:, None]) & (up_j < a_j[:, None]), a_j > b_j,
                            a_i > b_i, (down_i > b_i[:, None]) & (down_i < a_i[:, None])])
    pts = np.column_stack([xy[vertex[used]], z[used]])
    return split_at(pts, np.cumsum(used.sum(axis=1))[:-1])


def _boundary_loops(edges: np.ndarray, outside: np.ndarray) -> List[List[int]]:
    """Chain the edges without a twin (face on the left) into closed vertex loops."""
    nxt: Dict[int, List[int]] = {}
    for k in np.flatnonzero(outside):
        nxt.setdefault(int(edges[k, 0]), []).append(int(edges[k, 1]))
    loops = []
    while nxt:
        start = next(iter(nxt))
        loop, v = [start], start
        while True:
            w = nxt[v].pop()
            if not nxt[v]:
                del nxt[v]
            if w == start:
                break
            loop.append(w)
            v = w
            if v not in nxt:
                raise RoofReconError("Footprint boundary does not close")
        loops.append(loop)
    return loops


def _curved_roof(part, f, face_z, height: HeightFunction, spacing_m: float) -> List[Surface]:
    """Triangles of a curved face: its (densified) rings plus interior points on a grid."""
    rings = part.rings[f]
    xyz = [np.column_stack([part.xy[r], [face_z[(f, int(v))] for v in r]]) for r in rings]
    xmin, ymin = part.xy[rings[0]].min(axis=0)
    xmax, ymax = part.xy[rings[0]].max(axis=0)
    g = np.mgrid[xmin + spacing_m / 2:xmax:spacing_m, ymin + spacing_m / 2:ymax:spacing_m].reshape(2, -1).T
    plan = [part.xy[r] for r in rings]
    g = g[points_in_rings(g, plan)] if len(g) else g
    dist = np.zeros(0)
    if len(g):
        a = np.concatenate(plan)
        b = np.concatenate([np.roll(p, -1, axis=0) for p in plan])
        d = b - a
        t = np.clip(((g[:, None, :] - a[None]) * d[None]).sum(-1) / np.maximum((d * d).sum(-1), 1e-12), 0, 1)
        dist = np.linalg.norm(g[:, None, :] - (a[None] + t[..., None] * d[None]), axis=-1).min(axis=1)
    floor_z = min(float(z[:, 2].min()) for z in xyz)
    # Interior points too close to a concave boundary can break the boundary edges: move them away,
    # and in the end mesh the rings alone (a coarser but closed roof).
    for clearance in (0.5, 1.0, None):
        keep = g[dist > clearance * spacing_m] if clearance is not None else g[:0]
        interior = np.column_stack([keep, np.maximum(height(keep), floor_z)]) if len(keep) else None
        try:
            pts, tris = triangulate_polygon(xyz[0], xyz[1:], interior, conforming=False)
        except RoofReconError:
            continue
        return [Surface(ROOF, ring) for ring in pts[tris]]  # views of one array: one gather, not one per triangle
    raise RoofReconError("Cannot mesh a curved roof face")


def _planarity_m(rings: Sequence[np.ndarray]) -> float:
    """Largest distance of the rings' vertices from their best-fit plane."""
    pts = np.concatenate(rings)
    q = pts - pts.mean(axis=0)
    normal = np.linalg.svd(q, full_matrices=False)[2][-1]
    return float(np.abs(q @ normal).max())


def partition_solid(part: PlanPartition, heights: Sequence[HeightFunction], ground_z: float,
                    curved: Sequence[int] = (), mesh_spacing_m: float = 1.0, min_wall_m: float = 0.1,
                    z_merge_m: float = 0.02, planarity_m: float = 0.01) -> Tuple[List[Surface], List[int]]:
    """Roof, wall and floor surfaces of one closed solid over a plan partition.

    heights[f] gives face f's roof height at (n, 2) plan points; curved faces are meshed at
    mesh_spacing_m. Returns the surfaces and, per surface, the face it roofs (-1 for walls/floor).
    """
    if len(part.rings) == 1 and not curved:
        prism = _prism(part, heights[0], ground_z, min_wall_m, z_merge_m)
        if prism is not None:
            return watertight(*prism)
    if curved:
        part = densify_edges(part, mesh_spacing_m, curved)
    # Beside a curved roof the pieces of a split edge may cross again: split until none does.
    for _ in range(4):
        split, snaps = _split_crossings(part, heights, z_merge_m)
        heights = _snap_heights(heights, snaps) if snaps else heights
        if split is part:
            break
        part = split
    face_z, stacks = _vertex_levels(part, heights, ground_z, min_wall_m, z_merge_m)
    xy = part.xy
    walls, pinched = _walls(part, face_z, stacks, ground_z)
    if pinched:
        _flatten_vertices(pinched, face_z, stacks, ground_z)
        walls, _ = _walls(part, face_z, stacks, ground_z)
    surfaces: List[Surface] = []
    owner: List[int] = []
    curved = set(curved)
    for f, rings in enumerate(part.rings):
        if f in curved:
            roof = _curved_roof(part, f, face_z, heights[f], mesh_spacing_m)
        else:
            xyz = [np.column_stack([xy[r], [face_z[(f, int(v))] for v in r]]) for r in rings]
            roof = [Surface(ROOF, xyz[0], xyz[1:])]
            if _planarity_m(xyz) > planarity_m:
                # Clamped or merged vertex heights bent the face: planar triangles on the same edges.
                pts, tris = triangulate_polygon(xyz[0], xyz[1:], conforming=False)
                roof = [Surface(ROOF, ring) for ring in pts[tris]]
        surfaces += roof
        owner += [f] * len(roof)
    floors = _floors(part, ground_z)
    return watertight(surfaces + walls + floors, owner + [-1] * (len(walls) + len(floors)))


def watertight(surfaces: Sequence[Surface], owner: Sequence[int],
               tolerance_m: float = WELD_M) -> Tuple[List[Surface], List[int]]:
    """The surfaces with every edge cut where a vertex of another surface lies on it (within
    tolerance_m), so that each edge is shared by exactly two surfaces as the strict closed-shell
    check of mesh tools wants (shell_check.shell_check); a surface narrower than tolerance_m
    (beside a plan edge shorter than that) is dropped with its owner entry, and its holes likewise."""
    rings = [r for s in surfaces for r in [s.ring] + list(s.holes)]
    fixed = conform_rings(rings, tolerance_m)
    out, out_owner, k = [], [], 0
    for s, o in zip(surfaces, owner):
        ring, holes = fixed[k], fixed[k + 1:k + 1 + len(s.holes)]
        k += 1 + len(s.holes)
        if len(ring) >= 3:
            out.append(Surface(s.semantic, ring, [h for h in holes if len(h) >= 3]))
            out_owner.append(o)
    return out, out_owner


def _floors(part: PlanPartition, ground_z: float) -> List[Surface]:
    """The ground surfaces: the partition's outer boundary loops, with the loops inside them as holes."""
    xy = part.xy
    edges, _, twin = part.directed_edges()
    loops = _boundary_loops(edges, twin < 0)
    outer = [lp for lp in loops if signed_area(xy[lp]) > 0]
    inner = [lp for lp in loops if signed_area(xy[lp]) <= 0]
    floors = []
    for lp in outer:
        ring = xy[lp]
        holes = [h for h in inner if points_in_rings(xy[h[:1]], [ring])[0]]
        floors.append(Surface(GROUND, np.column_stack([ring[::-1], np.full(len(lp), ground_z)]),
                              [np.column_stack([xy[h][::-1], np.full(len(h), ground_z)]) for h in holes]))
    return floors


def _prism(part: PlanPartition, height: HeightFunction, ground_z: float, min_wall_m: float,
           z_merge_m: float) -> Optional[Tuple[List[Surface], List[int]]]:
    """partition_solid of a one-face partition at one height (a footprint extruded, LoD1): no stack
    levels to merge or walls to pinch, so one rectangle per outer edge; None when the face is not level."""
    rings = part.rings[0]
    xy = part.xy
    z = np.maximum(height(xy[np.concatenate(rings)]), ground_z + min_wall_m)
    top = float(z[0])
    if not (np.all(z == top) and np.isfinite(top) and top - ground_z > z_merge_m):
        return None
    roof = [np.column_stack([xy[r], np.full(len(r), top)]) for r in rings]
    edges, _, twin = part.directed_edges()
    outer = edges[twin < 0]  # (an edge run both ways is inside the face: no wall)
    corners = outer[:, [0, 1, 1, 0]].ravel()
    pts = np.column_stack([xy[corners], np.tile([ground_z, ground_z, top, top], len(outer))])
    walls = [Surface(WALL, r) for r in split_at(pts, np.arange(4, len(pts), 4))]
    floors = _floors(part, ground_z)
    return [Surface(ROOF, roof[0], roof[1:])] + walls + floors, [0] + [-1] * (len(walls) + len(floors))


def _walls(part: PlanPartition, face_z, stacks, ground_z: float) -> Tuple[List[Surface], List[int]]:
    """Wall pieces of every step and outer edge, and the plan vertices where walls pinch: the same
    vertical segment used by more than two walls (heights alternating around the vertex)."""
    xy = part.xy
    edges, faces, twin = part.directed_edges()
    i, j = edges[:, 0], edges[:, 1]
    other = np.where(twin >= 0, faces[twin], -1).tolist()
    a_i, a_j = (np.array([face_z[(f, v)] for f, v in zip(faces.tolist(), end.tolist())]) for end in (i, j))
    b_i, b_j = (np.array([face_z[(g, v)] if g >= 0 else ground_z for g, v in zip(other, end.tolist())])
                for end in (i, j))
    step = ~((a_i < b_i) | (a_j < b_j) | ((a_i == b_i) & (a_j == b_j)))  # else built from the other side, or flat
    if not step.any():
        return [], []
    i, j = i[step], j[step]
    walls = [Surface(WALL, r) for r in _wall_rings(xy, i, j, a_i[step], a_j[step], b_i[step], b_j[step], stacks)]
    at = list(zip(i.tolist(), j.tolist()))
    rings, ids = _weld(walls)
    lengths = np.array([len(r) for r in rings])
    owner = np.repeat(np.arange(len(rings)), lengths)
    pairs = np.stack([ids, ids[next_in_ring(lengths)]], axis=1)
    _, inverse, counts = np.unique(_pair_keys(pairs, int(ids.max()) + 1), return_inverse=True,
                                   return_counts=True)
    shared = counts[inverse] > 1
    allc = np.concatenate(rings)
    pinched = set()
    for w, a in zip(owner[shared], pairs[shared, 0]):
        p = allc[np.flatnonzero(ids == a)[0], :2]
        i, j = at[w]
        pinched.add(i if np.allclose(xy[i], p, atol=1e-4) else j)
    return walls, sorted(pinched)


def _flatten_vertices(vertices: Sequence[int], face_z, stacks, ground_z: float, max_spread_m: float = 3.0):
    """Give all faces one height (their median) at pinched vertices, so no wall starts there."""
    incident: Dict[int, List[int]] = {}
    for f, v in face_z:
        incident.setdefault(v, []).append(f)
    for v in vertices:
        zs = np.array([face_z[(f, v)] for f in incident.get(v, [])])
        if len(zs) and np.ptp(zs) <= max_spread_m:
            common = float(np.median(zs))
            for f in incident[v]:
                face_z[(f, v)] = common
            stacks[v] = np.array(sorted({ground_z, common}))


def _weld(surfaces: Sequence[Surface], precision_m: float = 1e-5):
    """The surfaces' rings and one id per ring vertex (equal ids: same point to precision_m)."""
    rings = [r for s in surfaces for r in [s.ring] + list(s.holes)]
    allc = np.concatenate(rings)
    _, ids = unique_rows(np.round(allc / precision_m).astype(np.int64))
    return rings, ids


def _pair_keys(pairs: np.ndarray, n: int) -> np.ndarray:
    return pairs[:, 0] * n + pairs[:, 1]


def solid_is_closed(surfaces: Sequence[Surface]) -> bool:
    """Closed as mesh tools test it (shell_check): vertices welded at 1 mm, every edge shared by
    exactly two surfaces, once in each direction."""
    return shell_check(surfaces).closed


def newell_normal(ring: np.ndarray) -> np.ndarray:
    # Centred first: with map coordinates (10^6 m) the products cancel, and a sliver's normal is noise.
    n = _newell_vector(ring - ring.mean(axis=0))
    return n / max(np.linalg.norm(n), 1e-300)


def surfaces_area_m2(surfaces: Sequence[Surface]) -> float:
    """Total area of planar surfaces: triangles by their cross product, polygons by half their rings'
    Newell vector (holes run the other way round and subtract), so no polygon is triangulated."""
    tri = np.array([s.ring for s in surfaces if len(s.ring) == 3 and not s.holes]).reshape(-1, 3, 3)
    area = 0.5 * float(np.linalg.norm(np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]), axis=1).sum())
    for s in surfaces:
        if len(s.ring) != 3 or s.holes:
            origin = s.ring.mean(axis=0)  # centred as in newell_normal
            area += 0.5 * float(np.linalg.norm(sum(_newell_vector(r - origin) for r in [s.ring] + list(s.holes))))
    return area


def _newell_vector(ring: np.ndarray) -> np.ndarray:
    """Twice the vector area of a closed 3D ring (Newell's method)."""
    nxt = np.roll(ring, -1, axis=0)
    return np.array([np.sum((ring[:, 1] - nxt[:, 1]) * (ring[:, 2] + nxt[:, 2])),
                     np.sum((ring[:, 2] - nxt[:, 2]) * (ring[:, 0] + nxt[:, 0])),
                     np.sum((ring[:, 0] - nxt[:, 0]) * (ring[:, 1] + nxt[:, 1]))])


def surface_triangles(surface: Surface) -> np.ndarray:
    """(T, 3, 3) triangles of one planar surface, oriented like the surface."""
    return surfaces_triangles([surface])


def surfaces_triangles(surfaces: Sequence[Surface]) -> np.ndarray:
    """(T, 3, 3) triangles of planar surfaces in order, each oriented like its surface: what
    surface_triangles gives for each, their polygons cut in one triangulate_polygons call."""
    pieces: List[np.ndarray] = []
    polygons, rings_3d, normals, at = [], [], [], []
    for s in surfaces:   # loop over surfaces: each one's projection along its normal
        if len(s.ring) == 3 and not s.holes:
            pieces.append(s.ring[None])
            continue
        normal = newell_normal(s.ring)
        axis = int(np.argmax(np.abs(normal)))
        perm = [c for c in range(3) if c != axis] + [axis]
        rings = [s.ring] + list(s.holes)
        polygons.append([r[:, perm] for r in rings])
        rings_3d += rings
        normals.append(normal)
        at.append(len(pieces))
        pieces.append(np.zeros((0, 3, 3)))
    if polygons:
        _, tris, counts = triangulate_polygons(polygons)
        tri = np.concatenate(rings_3d)[tris]          # (the same vertices, not projected)
        tn = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
        flip = np.einsum("ij,ij->i", tn, np.repeat(np.array(normals), counts, axis=0)) < 0
        tri[flip] = tri[flip][:, [0, 2, 1]]
        for k, part in zip(at, np.split(tri, np.cumsum(counts)[:-1])):
            pieces[k] = part
    return np.concatenate(pieces) if pieces else np.zeros((0, 3, 3))


def solid_volume_m3(surfaces: Sequence[Surface]) -> float:
    """Signed volume (divergence theorem): positive when the surfaces face outwards."""
    tri = surfaces_triangles(surfaces)
    origin = tri.reshape(-1, 3).mean(axis=0)
    t = tri - origin
    return float(np.einsum("ij,ij->i", t[:, 0], np.cross(t[:, 1], t[:, 2])).sum() / 6.0)


def solid_problems(surfaces: Sequence[Surface], planarity_m: float = 0.02) -> List[str]:
    """What keeps surfaces from being a valid solid: open edges, inward orientation, surfaces that
    self-intersect (seen along their normal) or are not planar; [] for a valid solid."""
    from shapely.geometry import Polygon

    if not solid_is_closed(surfaces):
        return ["not closed"]
    problems = []
    for k, s in enumerate(surfaces):
        normal = newell_normal(s.ring)
        keep = [c for c in range(3) if c != int(np.argmax(np.abs(normal)))]
        if not Polygon(s.ring[:, keep], [h[:, keep] for h in s.holes]).is_valid:
            problems.append(f"surface {k} self-intersects")
        pts = np.concatenate([s.ring] + list(s.holes))
        if np.abs((pts - pts.mean(axis=0)) @ normal).max() > planarity_m:
            problems.append(f"surface {k} is not planar")
    if solid_volume_m3(surfaces) <= 0:
        problems.append("faces point inwards")
    return problems
