"""Roof topology: which primitives of a building touch, and how their faces meet.

The footprint is partitioned among the building's primitives on a fine grid (nearest inlier,
small islands removed), so faces tile it without gaps or overlaps. Where two
adjacent planes intersect near their shared boundary (a ridge or a valley, the roof topology
graph's intersection edges), the boundary is moved onto their intersection line; elsewhere the
boundary is a step edge (vertical wall). The grid regions are polygonized, their shared arcs
simplified once, and the faces rebuilt from those arcs so neighbours share every edge.
"""
from __future__ import annotations

import struct
from collections import defaultdict
from dataclasses import dataclass
from typing import Dict, List, Optional, Sequence, Tuple

import numpy as np
from affine import Affine
from scipy import ndimage
from shapely.affinity import translate
from shapely import wkb
from shapely.geometry import LineString, MultiLineString, Polygon
from shapely.ops import linemerge, polygonize, unary_union
from shapely.prepared import prep

from ..alpha_shape import point_spacing_m
from .plan_partition import welded_faces
from ..primitives.types import PLANE, RoofPrimitive

# Partition grid: cells of half a point spacing within these bounds, a margin of cells around the footprint.
GRID_CELL_M = (0.1, 0.5)
GRID_MARGIN_CELLS = 4
MIN_REGION_CELLS = 4            # grid regions smaller than this (or than the smallest face) are merged away
DEFAULT_SPACING_M = 0.5         # point spacing assumed with fewer than 2 inliers
REFIT_NEIGHBOURS = 8            # k nearest inliers of a point moved to its best-fitting primitive
# A point hidden under higher roof points (a lidar roof under an eave) rises above its neighbours by
# at least this, and by this many primitive RMSEs: well above the noise (a raw satellite cloud's
# neighbours differ by a metre too).
HIDDEN_MIN_RISE_M = 1.0
HIDDEN_RISE_RMSES = 5.0
MIN_REACH_M = 2.0               # a boundary moves onto a ridge line from this far at least ...
REACH_SPACINGS = 4.0            # ... or this many point spacings
MISFIT_RMSES = 3.0              # a cell keeps its label when its point fits it better by this many RMSEs
RIDGE_SIDE_SHARE = 0.75         # a ridge: each plane has at least this share of its inliers on its side of the line
ARC_TOLERANCE_CELLS = 1.0       # boundary arcs simplified to this many grid cells
RIDGE_ARC_TOLERANCES = 2.5      # arc points within this many arc tolerances of a ridge line are on it
NODE_LINES_MIN_SINGULAR = 0.2   # ridge lines through a node meet at one point unless nearly parallel (SVD)
NODE_KEY_PER_M = 1e6            # arc ends are one node when they agree to the micrometre


@dataclass
class RoofEdge:
    """An edge of the roof topology graph between two primitives (by primitive_id)."""
    a: int
    b: int
    kind: str                        # "ridge", "valley" or "step"
    length_m: float


@dataclass
class RoofTopology:
    faces: List[Tuple[int, Polygon]]   # (index into the primitives list, plan polygon), tiling the footprint
    edges: List[RoofEdge]


def plane_height_coefficients(primitive: RoofPrimitive, origin: np.ndarray) -> Optional[np.ndarray]:
    """(h0, dh/dx, dh/dy) of a plane about origin; None for curved or vertical primitives."""
    if primitive.kind != PLANE:
        return None
    h = primitive.height_at(np.array([origin, origin + [1.0, 0.0], origin + [0.0, 1.0]]))
    if not np.all(np.isfinite(h)):
        return None
    return np.array([h[0], h[1] - h[0], h[2] - h[0]])


def intersection_line(coef_a: np.ndarray, coef_b: np.ndarray,
                      min_angle_deg: float = 5.0) -> Optional[Tuple[np.ndarray, float]]:
    """Plan line n . u = c (local coordinates) where two planes have equal height; None if ~parallel."""
    f = coef_a - coef_b
    g = float(np.hypot(f[1], f[2]))
    if g < np.tan(np.radians(min_angle_deg)):
        return None
    return f[1:] / g, -f[0] / g


class _Grid:
    """Square cells over a building, row 0 at the north edge (rasterio convention)."""

    def __init__(self, bounds, cell_m: float):
        xmin, ymin, xmax, ymax = bounds
        self.cell = cell_m
        self.cols = int(np.ceil((xmax - xmin) / cell_m)) + 1
        self.rows = int(np.ceil((ymax - ymin) / cell_m)) + 1
        self.x0, self.y1 = xmin, ymin + self.rows * cell_m
        self.transform = Affine(cell_m, 0.0, self.x0, 0.0, -cell_m, self.y1)

    def index(self, xy: np.ndarray):
        col = np.floor((xy[:, 0] - self.x0) / self.cell).astype(np.int64)
        row = np.floor((self.y1 - xy[:, 1]) / self.cell).astype(np.int64)
        inside = (row >= 0) & (row < self.rows) & (col >= 0) & (col < self.cols)
        return np.clip(row, 0, self.rows - 1), np.clip(col, 0, self.cols - 1), inside

    def centers(self):
        c, r = np.meshgrid(np.arange(self.cols) + 0.5, np.arange(self.rows) + 0.5)
        return self.x0 + c * self.cell, self.y1 - r * self.cell

    def sample(self, labels: np.ndarray, xy: np.ndarray) -> np.ndarray:
        row, col, inside = self.index(np.asarray(xy, dtype=np.float64).reshape(-1, 2))
        return np.where(inside, labels[row, col], -1)


def _fill_nearest(labels: np.ndarray) -> np.ndarray:
    unknown = labels < 0
    if not unknown.any() or unknown.all():
        return labels
    _, (ri, ci) = ndimage.distance_transform_edt(unknown, return_indices=True)
    return labels[ri, ci]


def _drop_small_regions(labels: np.ndarray, n_labels: int, min_cells: int) -> np.ndarray:
    if labels.size >= min_cells and labels.min() == labels.max():
        return labels.copy()  # one label over the whole grid: one region, and not a small one
    out = labels.copy()
    # Each label's regions are found within its bounding box (one pass over the grid for all boxes).
    for k, box in enumerate(ndimage.find_objects(labels + 1, max_label=n_labels + 1)[:n_labels]):
        if box is None:
            continue
        comp, _ = ndimage.label(labels[box] == k)
        sizes = np.bincount(comp.ravel())
        small = sizes < min_cells
        small[0] = False
        out[box][small[comp]] = -1
    return _fill_nearest(out)


def _grown(box: Tuple[slice, slice], cells: int, shape) -> Tuple[slice, slice]:
    """A bounding box grown by `cells` on every side, within the grid."""
    return tuple(slice(max(s.start - cells, 0), min(s.stop + cells, n)) for s, n in zip(box, shape))


def _adjacent_pairs(labels: np.ndarray) -> Dict[Tuple[int, int], int]:
    """Label pairs sharing a cell edge, with the number of shared cell edges."""
    a = np.concatenate([labels[:, :-1].ravel(), labels[:-1, :].ravel()])
    b = np.concatenate([labels[:, 1:].ravel(), labels[1:, :].ravel()])
    diff = (a != b) & (a >= 0) & (b >= 0)
    if not diff.any():
        return {}
    n = int(labels.max()) + 1
    keys, counts = np.unique(np.minimum(a[diff], b[diff]) * n + np.maximum(a[diff], b[diff]), return_counts=True)
    return {(int(k // n), int(k % n)): int(c) for k, c in zip(keys, counts)}


def label_roof_grid(grid: _Grid, xy: np.ndarray, point_label: np.ndarray, n_labels: int,
                    min_face_area_m2: float, k_nearest: int = 1, tree=None) -> np.ndarray:
    """Each cell gets the primitive most of its k nearest inliers belong to (k = 1: the Voronoi
    partition of the inliers, which keeps step edges sharpest; stray inliers only make islands,
    and islands smaller than min_face_area_m2 are given to their surroundings). tree: a cKDTree of
    xy[point_label >= 0] when the caller has one."""
    from scipy.spatial import cKDTree

    ok = point_label >= 0
    k = int(min(k_nearest, ok.sum()))
    if k == 1:
        labels = nearest_inlier_labels(grid, xy[ok], point_label[ok], tree=tree)
    else:
        cx, cy = grid.centers()
        cells = np.column_stack([cx.ravel(), cy.ravel()])
        _, nn = cKDTree(xy[ok]).query(cells, k=k)
        flat = np.repeat(np.arange(len(cells)) * n_labels, k) + point_label[ok][nn].ravel()
        votes = np.bincount(flat, minlength=len(cells) * n_labels).reshape(len(cells), n_labels)
        labels = np.argmax(votes, axis=1).reshape(grid.rows, grid.cols).astype(np.int64)
    min_cells = max(4, int(min_face_area_m2 / grid.cell ** 2))
    return _drop_small_regions(labels, n_labels, min_cells)


def nearest_inlier_labels(grid: _Grid, xy: np.ndarray, label: np.ndarray, block_cells: int = 4,
                          tree=None) -> np.ndarray:
    """(rows, cols) label of the inlier nearest to each cell centre, mostly found a block of cells at a time.

    Let a block's centre c have its nearest inlier p at distance d and h be the block's half-diagonal:
    a cell x of the block is within d + h of p, and an inlier of another label at more than d + 2h from c
    is farther than d + h from x. So when no inlier of another label lies within d + 2h of c, the whole
    block takes p's label; only the other cells are queried one by one (the same tree answers them, so
    the labels are those of a query per cell, ties included).
    """
    from scipy.spatial import cKDTree

    if len(label) and label.min() == label.max():
        return np.full((grid.rows, grid.cols), label[0], np.int64)  # every inlier has the one label
    tree = cKDTree(xy) if tree is None else tree
    rows, cols = -(-grid.rows // block_cells), -(-grid.cols // block_cells)
    c, r = np.meshgrid((np.arange(cols) + 0.5) * block_cells, (np.arange(rows) + 0.5) * block_cells)
    centres = np.column_stack([(grid.x0 + c * grid.cell).ravel(), (grid.y1 - r * grid.cell).ravel()])
    d, nearest = tree.query(centres, k=1)
    clear_m = d + 2.0 * np.sqrt(0.5) * block_cells * grid.cell + 1e-6   # the margin covers rounding
    uniform = _other_label_distance(xy, label, centres, label[nearest], float(clear_m.max())) > clear_m
    block = np.where(uniform, label[nearest], -1).reshape(rows, cols)
    out = np.repeat(np.repeat(block, block_cells, axis=0), block_cells, axis=1)[:grid.rows, :grid.cols].ravel()
    todo = np.flatnonzero(out < 0)
    r, c = np.divmod(todo, grid.cols)
    out[todo] = label[tree.query(np.column_stack([grid.x0 + (c + 0.5) * grid.cell,
                                                  grid.y1 - (r + 0.5) * grid.cell]), k=1)[1]]
    return out.reshape(grid.rows, grid.cols).astype(np.int64)


def _other_label_distance(xy: np.ndarray, label: np.ndarray, at: np.ndarray, own: np.ndarray,
                          upto_m: float) -> np.ndarray:
    """Distance from points `at` to the nearest point xy of a label other than their own; inf beyond upto_m."""
    from scipy.spatial import cKDTree

    out = np.full(len(at), np.inf)
    if len(np.unique(label)) < 2:
        return out
    for k in np.unique(own):  # loop over labels
        sel = own == k
        tree = cKDTree(xy[label != k], balanced_tree=False, compact_nodes=False)  # distances only: quick to build
        out[sel] = tree.query(at[sel], k=1, distance_upper_bound=upto_m)[0]
    return out


def best_fitting_labels(xyz: np.ndarray, point_label: np.ndarray, primitives: Sequence[RoofPrimitive],
                        k_nearest: int = 8, margin_m: float = 0.05,
                        neighbours: Optional[np.ndarray] = None) -> np.ndarray:
    """Give each labelled point the primitive, among those of its k nearest labelled neighbours, whose
    height fits it best: RANSAC inlier sets overlap where a large plane's distance band takes in
    points of a small roof part beside it, and those points must not extend the large plane's face.
    neighbours: the (labelled points, k) indices of their k nearest labelled points, when already found."""
    from scipy.spatial import cKDTree

    ok = np.flatnonzero(point_label >= 0)
    k = int(min(k_nearest, len(ok)))
    if k < 2:
        return point_label
    lab = point_label[ok]
    nn = cKDTree(xyz[ok, :2]).query(xyz[ok, :2], k=k)[1] if neighbours is None else neighbours
    cand = np.column_stack([lab, lab[nn]])                                # own label, then neighbours'
    residual = np.full(cand.shape, np.inf)
    for j, prim in enumerate(primitives):  # each primitive evaluated only where it is a candidate
        hit = cand == j
        rows = np.flatnonzero(hit.any(axis=1))
        if len(rows):
            r = np.abs(xyz[ok[rows], 2] - prim.height_at(xyz[ok[rows], :2]))
            residual[rows] = np.where(hit[rows], np.where(np.isfinite(r), r, np.inf)[:, None], residual[rows])
    best = cand[np.arange(len(ok)), np.argmin(residual, axis=1)]
    own = residual[:, 0]
    switch = residual.min(axis=1) < own - margin_m
    out = point_label.copy()
    out[ok[switch]] = best[switch]
    return out


def snap_ridges(grid: _Grid, labels: np.ndarray, xy: np.ndarray, point_label: np.ndarray,
                coefs: Sequence[Optional[np.ndarray]], step_m: float, reach_m: float,
                z: Optional[np.ndarray] = None,
                misfit_m: float = np.inf) -> Tuple[np.ndarray, Dict[Tuple[int, int], Tuple[str, np.ndarray, float]]]:
    """Move the boundary of intersecting adjacent planes onto their intersection line.

    A pair qualifies when the two inlier sets lie on opposite sides of the line and the planes'
    heights differ by less than step_m along their current boundary. With the points' heights z, a
    cell whose nearest point (within reach) fits its own plane better by more than misfit_m than
    the plane across the line keeps its label: there the faces meet at a step, not on the line.
    Returns the new labels and {pair: (kind "ridge"/"valley", line normal, line offset)}.
    """
    from scipy.spatial import cKDTree

    cx, cy = grid.centers()
    dist = {}
    ridges = {}
    out = labels.copy()
    boxes = ndimage.find_objects(labels + 1)
    labelled = np.flatnonzero(point_label >= 0)
    tree = cKDTree(xy[labelled]) if z is not None and len(labelled) else None
    for (a, b), _ in _adjacent_pairs(labels).items():
        if coefs[a] is None or coefs[b] is None:
            continue
        line = intersection_line(coefs[a], coefs[b])
        if line is None:
            continue
        f = coefs[a] - coefs[b]
        fa = f[0] + xy[point_label == a] @ f[1:]
        fb = f[0] + xy[point_label == b] @ f[1:]
        if len(fa) == 0 or len(fb) == 0:
            continue
        side = np.sign(np.median(fa))
        if (side == 0 or np.mean(np.sign(fa) == side) < RIDGE_SIDE_SHARE
                or np.mean(np.sign(fb) == -side) < RIDGE_SIDE_SHARE):
            continue
        boundary = _pair_boundary(labels, a, b, boxes)
        fcell = f[0] + f[1] * cx[boundary] + f[2] * cy[boundary]
        if not len(fcell) or np.median(np.abs(fcell)) > step_m:
            continue
        for k in (a, b):
            if k not in dist:
                dist[k] = _distance_to_label(labels, k, boxes[k], grid.cell, reach_m)
        # The cells of each near the other one, found in the other's window (where its distances are).
        for k, near in ((a, b), (b, a)):
            window, d = dist[near]
            contested = (labels[window] == k) & (d < reach_m)
            x, y = cx[window][contested], cy[window][contested]
            to = np.where(np.sign(f[0] + f[1] * x + f[2] * y) == side, a, b)
            if tree is not None:
                flip = np.flatnonzero(to != k)
                d_near, p = tree.query(np.column_stack([x[flip], y[flip]]), k=1, distance_upper_bound=reach_m)
                flip, p = flip[np.isfinite(d_near)], labelled[p[np.isfinite(d_near)]]
                own = np.abs(z[p] - coefs[k][0] - xy[p] @ coefs[k][1:])
                other = np.abs(z[p] - coefs[near][0] - xy[p] @ coefs[near][1:])
                to[flip[(point_label[p] == k) & (other - own > misfit_m)]] = k
            out[window][contested] = to
        # Side a holds where a is the lower plane: the roof is the lower envelope, a ridge.
        ridges[(a, b)] = ("ridge" if side < 0 else "valley", line[0], line[1])
    return out, ridges


def _distance_to_label(labels: np.ndarray, k: int, box, cell_m: float, reach_m: float):
    """Distance (m) to the nearest cell of label k in k's bounding box grown by the reach (all of k's
    cells lie inside it, so distances there are exact; cells beyond are farther): (window, distances)."""
    window = _grown(box, int(np.ceil(reach_m / cell_m)) + 1, labels.shape)
    return window, ndimage.distance_transform_edt(labels[window] != k) * cell_m


def _pair_boundary(labels: np.ndarray, a: int, b: int, boxes) -> np.ndarray:
    """Cells of label a or b touching a cell of the other one (searched in their bounding boxes)."""
    mask = np.zeros(labels.shape, bool)
    for la, lb in ((a, b), (b, a)):
        window = _grown(boxes[la], 1, labels.shape)
        sub = labels[window]
        mask[window] |= (sub == la) & ndimage.binary_dilation(sub == lb)
    return mask


def _arc_probes(grid: _Grid, coords: np.ndarray) -> np.ndarray:
    """Two points half a cell left and right of an arc's middle segment."""
    k = max((len(coords) - 1) // 2, 0)
    p, q = coords[k], coords[min(k + 1, len(coords) - 1)]
    d = q - p
    d = d / max(np.linalg.norm(d), 1e-12)
    mid = (p + q) / 2.0
    normal = np.array([-d[1], d[0]]) * grid.cell * 0.5
    return np.array([mid + normal, mid - normal])


def _node_key(p) -> Tuple[int, int]:
    return int(round(p[0] * NODE_KEY_PER_M)), int(round(p[1] * NODE_KEY_PER_M))


def _region_rings(grid: _Grid, labels: np.ndarray) -> MultiLineString:
    """The rings of the label regions (GDAL's polygonizing) in order, as lines of one MultiLineString
    built from WKB in one call: the same linework as the regions' boundaries, without making polygons."""
    from rasterio import features

    rings = [np.asarray(r, dtype="<f8") for g, _ in features.shapes(labels.astype(np.int32), connectivity=4,
                                                                    transform=grid.transform)
             for r in g["coordinates"]]
    return wkb.loads(struct.pack("<BII", 1, 5, len(rings)) +
                     b"".join(struct.pack("<BII", 1, 2, len(r)) + r.tobytes() for r in rings))


def on_line(coords: np.ndarray, normal: np.ndarray, offset: float, tolerance_m: float) -> np.ndarray:
    """Which vertices lie within tolerance_m of the plan line normal . u = offset."""
    return np.abs(coords @ normal - offset) <= tolerance_m


def ridge_arc(coords: np.ndarray, normal: np.ndarray, offset: float, tolerance_m: float,
              simplify_m: float) -> np.ndarray:
    """The boundary of two intersecting planes: a straight piece of their intersection line where it
    runs along the line, the grid boundary (simplified) where it leaves it (beyond a hip's foot the
    two faces can meet at a step). A chord from end to end would cut across one face there. The ends
    stay for the caller to move onto the lines of their node."""
    on = on_line(coords, normal, offset, tolerance_m)
    if on.all():
        return coords[[0, -1]]
    c = coords.copy()
    inner = on.copy()
    inner[[0, -1]] = False
    c[inner] -= (c[inner] @ normal - offset)[:, None] * normal
    keep = ~on | np.r_[True, ~on[:-1]] | np.r_[~on[1:], True]  # off the line, and each run's ends
    c = c[keep]
    s = np.asarray(LineString(c).simplify(simplify_m, preserve_topology=False).coords)
    return s if len(s) >= 2 else c


def _snapped_arcs(grid: _Grid, labels: np.ndarray, ridges: Dict, tolerance_m: float,
                  reach_m: float) -> List[LineString]:
    """Region boundaries as arcs: ridge arcs on their intersection lines, others simplified."""
    noded = unary_union(_region_rings(grid, labels))
    merged = linemerge(noded) if hasattr(noded, "geoms") else noded
    arcs = list(merged.geoms) if hasattr(merged, "geoms") else [merged]
    node_lines = defaultdict(list)
    kinds = []
    coords = [np.asarray(arc.coords) for arc in arcs]
    sides = grid.sample(labels, np.concatenate([_arc_probes(grid, c) for c in coords])).reshape(-1, 2).tolist()
    for arc, c, (left, right) in zip(arcs, coords, sides):
        pair = (min(left, right), max(left, right))
        ridge = ridges.get(pair)
        kinds.append(ridge)
        if ridge is not None and not arc.is_ring:
            on = on_line(c, ridge[1], ridge[2], RIDGE_ARC_TOLERANCES * tolerance_m)
            for end, end_on in ((c[0], on[0]), (c[-1], on[-1])):
                if end_on:  # an end where the boundary has left the line (a step beyond the ridge) stays
                    node_lines[_node_key(end)].append((ridge[1], ridge[2], end))
    moved = {}
    for key, lines in node_lines.items():
        p = lines[0][2]
        normals = np.array([ln[0] for ln in lines])
        offsets = np.array([ln[1] for ln in lines])
        if len(lines) > 1 and np.linalg.svd(normals, compute_uv=False)[-1] > NODE_LINES_MIN_SINGULAR:
            q = np.linalg.lstsq(normals, offsets, rcond=None)[0]
        else:
            q = p - (normals[0] @ p - offsets[0]) * normals[0]
        if np.linalg.norm(q - p) <= reach_m:
            moved[key] = q
    out = []
    for arc, c, ridge in zip(arcs, coords, kinds):
        if ridge is not None and not arc.is_ring:
            c = ridge_arc(c, ridge[1], ridge[2], RIDGE_ARC_TOLERANCES * tolerance_m, tolerance_m)
        else:
            s = np.asarray(arc.simplify(tolerance_m, preserve_topology=False).coords)
            c = s if len(s) >= (4 if arc.is_ring else 2) else c
        if not arc.is_ring:
            c = c.copy()
            c[0] = moved.get(_node_key(c[0]), c[0])
            c[-1] = moved.get(_node_key(c[-1]), c[-1])
        if len(c) >= 2 and np.linalg.norm(c[-1] - c[0]) + (len(c) > 2) > 0:
            out.append(LineString(c))
    return out


def _faces_from_arcs(arcs: List[LineString], footprint: Polygon, grid: _Grid, labels: np.ndarray,
                     min_face_area_m2: float) -> List[Tuple[int, Polygon]]:
    rings = [LineString(footprint.exterior.coords)] + [LineString(r.coords) for r in footprint.interiors]
    inside = prep(footprint)
    cells = [(p, rp) for p in polygonize(unary_union(arcs + rings))
             for rp in [p.representative_point()] if p.area > 1e-9 and inside.contains(rp)]
    by_label = defaultdict(list)
    at = grid.sample(labels, np.array([[rp.x, rp.y] for _, rp in cells]).reshape(-1, 2))
    for (p, _), label in zip(cells, at):
        by_label[int(label)].append(p)
    faces = []
    for label, polys in by_label.items():
        u = unary_union(polys)
        faces.extend((label, g) for g in getattr(u, "geoms", [u]) if isinstance(g, Polygon))
    return _merge_slivers(faces, min_face_area_m2)


def _valid_parts(polygon: Polygon) -> List[Polygon]:
    """The polygon, or its parts once a ring touching itself is made a shell and a hole (vertices kept)."""
    if polygon.is_valid:
        return [polygon]
    fixed = polygon.buffer(0)
    return [g for g in getattr(fixed, "geoms", [fixed]) if isinstance(g, Polygon) and g.area > 0]


def _merge_slivers(faces: List[Tuple[int, Polygon]], min_area_m2: float) -> List[Tuple[int, Polygon]]:
    """Small faces join the neighbour they share the longest edge with (when that stays one polygon)."""
    faces = sorted(faces, key=lambda f: f[1].area, reverse=True)
    i = len(faces) - 1
    while i >= 0 and len(faces) > 1:
        label, poly = faces[i]
        if poly.area < min_area_m2:
            best, best_len = None, 0.0
            for j, (_, other) in enumerate(faces):
                if j != i and other.intersects(poly):
                    shared = other.boundary.intersection(poly.boundary).length
                    if shared > best_len:
                        best, best_len = j, shared
            if best is not None:
                merged = unary_union([faces[best][1], poly])
                if isinstance(merged, Polygon) and merged.is_valid:
                    faces[best] = (faces[best][0], merged)
                    del faces[i]
        i -= 1
    return faces


def under_higher_points(xyz: np.ndarray, radius_m: float, rise_m: float = 1.0,
                        group: Optional[np.ndarray] = None, k_nearest: int = 16) -> np.ndarray:
    """Points with one of their k nearest within radius_m in plan (of their group, e.g. building)
    more than rise_m higher.

    Lidar sees roofs under eaves and at the foot of walls; a roof seen from above (one height per
    plan position, as LoD2.2 and a satellite DSM) passes over them.
    """
    from scipy.spatial import cKDTree

    xyz = np.asarray(xyz, dtype=np.float64).reshape(-1, 3)
    if len(xyz) < 2:
        return np.zeros(len(xyz), bool)
    d, nb = cKDTree(xyz[:, :2]).query(xyz[:, :2], k=int(min(k_nearest, len(xyz))), distance_upper_bound=radius_m)
    found = np.isfinite(d)
    nb = np.where(found, nb, 0)
    if group is not None:
        found &= group[nb] == group[:, None]
    return np.any(found & (xyz[nb, 2] > xyz[:, 2:3] + rise_m), axis=1)


def _inlier_neighbours(inliers: np.ndarray, k_nearest: int):
    """One kd-tree of a building's inliers (local plan coordinates, exact shifts of the map ones, so
    the same neighbours) for the best-fitting labels, the point spacing and the grid labels: the tree,
    point_spacing_m of the inliers and each one's k nearest (itself first; None for < 2 inliers)."""
    from scipy.spatial import cKDTree

    if len(inliers) < 2:
        return None, point_spacing_m(inliers), None
    tree = cKDTree(inliers)
    d, nn = tree.query(inliers, k=int(min(k_nearest, len(inliers))))
    # The nearest other point is the nearest distinct one unless points coincide (then spacing is
    # taken over the distinct points, as point_spacing_m does).
    spacing = float(np.median(d[:, 1])) if np.all(d[:, 1] > 0) else point_spacing_m(inliers)
    return tree, spacing, nn


def roof_topology(xy: np.ndarray, point_label: np.ndarray, primitives: Sequence[RoofPrimitive],
                  footprint: Polygon, cell_m: Optional[float] = None, step_m: float = 0.5,
                  min_face_area_m2: float = 1.0, max_cells: int = 400_000,
                  z: Optional[np.ndarray] = None) -> RoofTopology:
    """Partition a building's footprint among its roof primitives.

    xy: the building's points in plan; point_label: index into `primitives` per point (-1: none);
    z: their heights, when given each point is first moved to its best-fitting nearby primitive.
    Faces are plan polygons (map coordinates) that tile the footprint; edges are the roof
    topology graph (adjacent primitives, by primitive_id, with ridge/valley/step kind).
    """
    xy = np.asarray(xy, dtype=np.float64).reshape(-1, 2)
    point_label = np.asarray(point_label, dtype=np.int64)
    origin = np.round(np.asarray(footprint.centroid.coords[0]))
    local = xy - origin
    fp = translate(footprint, -origin[0], -origin[1])
    refit = z is not None and len(primitives) > 1
    tree, spacing, neighbours = _inlier_neighbours(local[point_label >= 0], REFIT_NEIGHBOURS if refit else 2)
    spacing = spacing or DEFAULT_SPACING_M
    if refit:
        # (best fitting only moves labelled points between primitives: the inliers stay the same)
        point_label = best_fitting_labels(np.column_stack([xy, z]), point_label, primitives, neighbours=neighbours)
        inliers = np.flatnonzero(point_label >= 0)
        rise = max(HIDDEN_MIN_RISE_M, HIDDEN_RISE_RMSES * float(np.median([p.rmse_m for p in primitives])))
        hidden = inliers[under_higher_points(np.column_stack([local[inliers], z[inliers]]), spacing, rise)]
        if len(hidden) and len(hidden) < len(inliers):
            point_label = point_label.copy()
            point_label[hidden] = -1  # the faces follow the roof seen from above
            tree = None
    if cell_m is None:
        cell_m = float(np.clip(spacing / 2.0, *GRID_CELL_M))
    xmin, ymin, xmax, ymax = fp.bounds
    cell_m = max(cell_m, float(np.sqrt((xmax - xmin + 1) * (ymax - ymin + 1) / max_cells)))
    margin = GRID_MARGIN_CELLS * cell_m
    grid = _Grid((xmin - margin, ymin - margin, xmax + margin, ymax + margin), cell_m)
    n = len(primitives)
    labels = label_roof_grid(grid, local, point_label, n, min_face_area_m2, tree=tree)
    coefs = [plane_height_coefficients(p, origin) for p in primitives]
    reach = max(MIN_REACH_M, REACH_SPACINGS * spacing)
    # the points' own fit decides where it clearly disagrees with the line (lidar); within the noise
    # (satellite clouds) the line does
    misfit = MISFIT_RMSES * float(np.median([p.rmse_m for p in primitives])) if refit else np.inf
    labels, ridges = snap_ridges(grid, labels, local, point_label, coefs, step_m, reach,
                                 z if refit else None, misfit)
    labels = _drop_small_regions(labels, n, max(MIN_REGION_CELLS, int(min_face_area_m2 / cell_m ** 2)))
    # One label over the grid: its only arc is the grid's edge, outside the footprint, which cuts no face.
    arcs = _snapped_arcs(grid, labels, ridges, ARC_TOLERANCE_CELLS * cell_m, reach) if labels.min() < labels.max() else []
    faces = _faces_from_arcs(arcs, fp, grid, labels, min_face_area_m2)
    # Back in map coordinates, vertices a few ulps apart can coincide: repair such faces there.
    faces = [(k, g) for k, p in faces if k >= 0 for g in _valid_parts(translate(p, origin[0], origin[1]))]
    # Welded as the solid will be: a face touching itself there falls apart into parts (merged below).
    faces = welded_faces(faces)
    if any(p.area < min_face_area_m2 for _, p in faces):  # a repair can split off a sliver
        faces = _merge_slivers(faces, min_face_area_m2)
    edges = [RoofEdge(primitives[a].primitive_id, primitives[b].primitive_id,
                      ridges[(a, b)][0] if (a, b) in ridges else "step", count * cell_m)
             for (a, b), count in _adjacent_pairs(labels).items()]
    return RoofTopology(faces, edges)


__all__ = ["RoofEdge", "RoofTopology", "roof_topology", "intersection_line", "plane_height_coefficients",
           "label_roof_grid", "nearest_inlier_labels", "snap_ridges", "best_fitting_labels", "under_higher_points"]
