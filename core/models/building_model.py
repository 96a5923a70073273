"""Building models: roof faces from the topology, walls draped to the DTM, a floor (LoD2.2),
plus LoD1.2 (footprint extruded to the median roof height) and LoD1.3 (one block per roof level)
for every building, which also stand in when the roof fit fails. Every input building gets a
BuildingModel, with status "ok", "fallback" (best LoD below 2.2) or "failed" and a reason.
"""
from __future__ import annotations

from collections import defaultdict
from dataclasses import dataclass, field
from typing import Dict, List, Optional, Sequence, Tuple

import numpy as np
from shapely.geometry import Polygon
from shapely.ops import unary_union

from .building_solid import ROOF, Surface, partition_solid, solid_is_closed, surfaces_area_m2, surfaces_triangles
from ..errors import Canceled, RoofReconError
from .plan_partition import PlanPartition, partition_from_polygons, split_at
from .triangulation import points_in_rings
from ..primitives.types import CYLINDER, PLANE, SPHERE, RoofPrimitive
from ..progress import NO_PROGRESS, Progress
from ..raster import Raster
from ..thresholds import WALL_SLOPE_DEG
from .roof_boundary import roof_outline
from .roof_topology import roof_topology

__all__ = ["RoofFace", "Surface", "BuildingModel", "build_building_models", "model_triangles",
           "solid_is_closed", "primitive_height", "outlines_by_building"]

LEVEL_GAP_M = 1.5           # roof parts whose typical heights differ more are separate LoD1.3 blocks
RIM_SHARE = 0.999           # a curved primitive's height past its rim: its height at this share of its radius
GROUND_PERCENTILE = 5.0     # the ground under a footprint: this percentile of the DTM along its outline
NO_DTM_DROP_M = 1.0         # without a DTM the ground lies this far below the lowest point
MIN_FOOTPRINT_AREA_M2 = 1.0  # points covering less in plan are no building (a wall, a pole)
MIN_BLOCK_HEIGHT_M = 0.5    # an LoD1.2 block rises at least this above the ground
ROOF_CAP_PERCENTILE = 99.5  # roof faces are capped this far above this percentile of the points' heights ...
ROOF_CAP_MARGIN_M = 2.0     # ... (a primitive extrapolated past its points can rise far above the roof)


@dataclass
class RoofFace:
    building_id: int
    primitive_id: int
    roof_shape: int
    kind: str
    polygon: Polygon              # 3D coordinates, valid in plan view
    slope_deg: float
    azimuth_deg: float
    rmse_m: float
    area_m2: float                # roof surface area (3D)
    n_points: int


@dataclass
class BuildingModel:
    building_id: int
    status: str                   # "ok", "fallback" or "failed"
    reason: str
    lod: str                      # best LoD available: "2.2", "1.3" or "1.2" ("" when failed)
    surfaces: Dict[str, List[Surface]] = field(default_factory=dict)
    footprint: Polygon = field(default_factory=Polygon)
    ground_z_m: float = float("nan")
    roof_z_min: float = float("nan")
    roof_z_median: float = float("nan")
    roof_z_max: float = float("nan")
    roof_shapes: Tuple[int, ...] = ()
    rmse_m: float = float("nan")
    n_points: int = 0


def primitive_height(primitive: RoofPrimitive, xy: np.ndarray) -> np.ndarray:
    """Roof height of a primitive, extended past a curved primitive's rim by its height at RIM_SHARE of
    its radius (from there on, not only where it is undefined: the height stays continuous, so walls
    beside it find where it crosses a neighbour's, not a jump)."""
    xy = np.asarray(xy, dtype=np.float64).reshape(-1, 2)
    if primitive.kind == SPHERE:
        c = np.asarray(primitive.params["center"], dtype=np.float64)[:2]
        return primitive.height_at(c + _within_rim(xy - c, primitive.params["radius"]))
    if primitive.kind == CYLINDER:
        a = np.asarray(primitive.params["axis_dir"], dtype=np.float64)[:2]
        a = a / max(np.linalg.norm(a), 1e-12)
        q = np.asarray(primitive.params["axis_point"], dtype=np.float64)[:2]
        along = np.outer((xy - q) @ a, a)
        return primitive.height_at(q + along + _within_rim(xy - q - along, primitive.params["radius"]))
    return primitive.height_at(xy)


def _within_rim(v: np.ndarray, radius) -> np.ndarray:
    """Plan offsets from a curved primitive's centre or axis, shortened to at most RIM_SHARE of its radius."""
    r = np.maximum(np.linalg.norm(v, axis=1), 1e-12)
    return v * np.minimum(1.0, RIM_SHARE * float(radius) / r)[:, None]


def _is_roof(primitive: RoofPrimitive) -> bool:
    if primitive.kind == PLANE:
        n = np.asarray(primitive.params["normal"], dtype=np.float64)
        return abs(n[2]) / max(np.linalg.norm(n), 1e-12) >= np.cos(np.radians(WALL_SLOPE_DEG))
    return primitive.kind in (CYLINDER, SPHERE)


def _largest_polygon(geom) -> Polygon:
    if geom is None or geom.is_empty:
        return Polygon()
    if not geom.is_valid:
        geom = geom.buffer(0)
    parts = [g for g in getattr(geom, "geoms", [geom]) if isinstance(g, Polygon) and not g.is_empty]
    return max(parts, key=lambda g: g.area) if parts else Polygon()


def ground_height_m(dtm: Raster, footprint: Polygon, spacing_m: float = 1.0) -> Optional[float]:
    """Low ground under a footprint: GROUND_PERCENTILE of the DTM along its (densified) outline."""
    ring = np.asarray(footprint.exterior.coords)
    seg = np.diff(ring, axis=0)
    n = np.maximum(np.ceil(np.hypot(seg[:, 0], seg[:, 1]) / spacing_m).astype(int), 1)
    t = np.concatenate([np.arange(k) / k for k in n])
    start = np.repeat(ring[:-1], n, axis=0)
    xy = start + np.repeat(seg, n, axis=0) * t[:, None]
    xy = np.vstack([xy, np.asarray(footprint.representative_point().coords)])
    z = dtm.sample(xy)
    z = z[np.isfinite(z)]
    return float(np.percentile(z, GROUND_PERCENTILE)) if len(z) else None


def _roof_height_at(part: PlanPartition, heights, xy: np.ndarray, face_inside=None) -> np.ndarray:
    """Height of the partition's faces at xy (nan outside them); face_inside: each face's mask of xy,
    when known."""
    z = np.full(len(xy), np.nan)
    for f, rings in enumerate(part.rings):
        inside = points_in_rings(xy, [part.xy[r] for r in rings]) if face_inside is None else face_inside[f]
        if inside.any():
            z[inside] = heights[f](xy[inside])
    return z


def _solid(polygons: Sequence[Polygon], heights, ground_z: float, curved=(), spacing_m: float = 1.0):
    part = partition_from_polygons(polygons, list(range(len(polygons))))
    heights = [heights[label] for label in part.labels]
    curved = [f for f, label in enumerate(part.labels) if label in set(curved)]
    surfaces, owner = partition_solid(part, heights, ground_z, curved, spacing_m)
    return part, heights, surfaces, owner


def _constant(z: float):
    return lambda xy: np.full(len(np.asarray(xy).reshape(-1, 2)), z)


def _lod2(bid, xyz, point_label, prims, footprint, ground_z, z_cap):
    """LoD2.2 solid, its roof faces and each face's mask of the points in it; raises RoofReconError
    when it cannot be closed."""
    topo = roof_topology(xyz[:, :2], point_label, prims, footprint, z=xyz[:, 2])
    if not topo.faces:
        raise RoofReconError("roof topology gave no faces")
    labels = [k for k, _ in topo.faces]
    polys = [p for _, p in topo.faces]

    def height(k):
        return lambda xy: np.minimum(primitive_height(prims[k], xy), z_cap)

    curved = [i for i, k in enumerate(labels) if prims[k].kind != PLANE]
    part, heights, surfaces, owner = _solid(polys, [height(k) for k in labels], ground_z, curved)
    if not solid_is_closed(surfaces):
        raise RoofReconError("LoD2.2 solid is not closed")
    faces, face_inside = [], []
    roofs_of = defaultdict(list)
    for s, o in zip(surfaces, owner):
        roofs_of[o].append(s)
    for f, rings in enumerate(part.rings):
        k = labels[part.labels[f]]
        prim = prims[k]
        roofs = roofs_of[f]
        ring_z = [np.column_stack([part.xy[r], heights[f](part.xy[r])]) for r in rings]
        # (all the points are tested, not only the face's inliers: the fit quality needs the others)
        inside = points_in_rings(xyz[:, :2], [part.xy[r] for r in rings])
        face_inside.append(inside)
        pts = xyz[(point_label == k) & inside]
        rmse = float(np.sqrt(np.mean(prim.distance(pts) ** 2))) if len(pts) else float("nan")
        area = surfaces_area_m2(roofs)
        faces.append(RoofFace(bid, prim.primitive_id, prim.roof_shape, prim.kind,
                              Polygon(ring_z[0], ring_z[1:]), float(prim.slope_deg), float(prim.azimuth_deg),
                              rmse, area, int(len(pts))))
    return part, heights, surfaces, faces, face_inside


def _lod13(part: PlanPartition, face_prims: List[int], xyz, point_label, ground_z):
    """One flat block per roof level: faces grouped by their primitives' median heights."""
    zmed = {}
    for k in set(face_prims):
        z = xyz[point_label == k, 2]
        zmed[k] = float(np.median(z)) if len(z) else np.nan
    order = sorted(zmed, key=lambda k: zmed[k])
    level, levels = {}, []
    for k in order:
        if not levels or zmed[k] - levels[-1][-1] > LEVEL_GAP_M:
            levels.append([])
        levels[-1].append(zmed[k])
        level[k] = len(levels) - 1
    groups = defaultdict(list)
    for f, k in enumerate(face_prims):
        groups[level[k]].append(part.face_polygon(f))
    polys, heights = [], []
    for lv, ps in groups.items():
        members = [k for k in level if level[k] == lv]
        # (a level of one primitive: the median of its points is already known)
        z = zmed[members[0]] if len(members) == 1 else float(np.median(xyz[np.isin(point_label, members), 2]))
        u = unary_union(ps)
        for g in getattr(u, "geoms", [u]):
            polys.append(g)
            heights.append(_constant(z))
    return _solid(polys, heights, ground_z)


def _model_building(bid: int, xyz: np.ndarray, pids: np.ndarray, prims: List[RoofPrimitive],
                    dtm: Raster, footprint, alpha_m, seen_xy=None) -> Tuple[List[RoofFace], BuildingModel]:
    model = BuildingModel(bid, "failed", "", "", n_points=len(xyz))
    if len(xyz) < 3:
        model.reason = "no points in the building" if len(xyz) == 0 else "fewer than 3 points"
        if footprint is not None:
            model.footprint = _largest_polygon(footprint)
        return [], model
    fp = _largest_polygon(footprint if footprint is not None else
                          roof_outline(xyz[:, :2], alpha_m, seen_xy=seen_xy))
    if fp.is_empty or fp.area < MIN_FOOTPRINT_AREA_M2:
        model.reason = "points cover no area in plan (only a wall?)"
        return [], model
    model.footprint = fp
    reasons = []
    ground = ground_height_m(dtm, fp)
    if ground is None:
        ground = float(xyz[:, 2].min()) - NO_DTM_DROP_M
        reasons.append(f"no DTM under the building: ground set {NO_DTM_DROP_M:g} m below its lowest point")
    model.ground_z_m = ground
    inside = points_in_rings(xyz[:, :2], [np.asarray(fp.exterior.coords)[:-1]] +
                             [np.asarray(r.coords)[:-1] for r in fp.interiors])
    z_in = xyz[inside, 2] if inside.any() else xyz[:, 2]
    z_med = max(float(np.median(z_in)), ground + MIN_BLOCK_HEIGHT_M)
    z_cap = float(np.percentile(z_in, ROOF_CAP_PERCENTILE)) + ROOF_CAP_MARGIN_M
    part12, h12, s12, _ = _solid([fp], [_constant(z_med)], ground)
    model.surfaces["1.2"] = s12
    best = (part12, h12, "1.2", None)
    index = {p.primitive_id: k for k, p in enumerate(prims)}
    uniq, inverse = np.unique(pids, return_inverse=True)
    point_label = np.array([index.get(int(u), -1) for u in uniq], np.int64)[inverse.reshape(-1)]
    roof = [k for k, p in enumerate(prims) if _is_roof(p) and np.sum(point_label == k) >= 3]
    faces: List[RoofFace] = []
    if not roof:
        reasons.append("no roof primitives" if not prims else "no usable roof primitives (walls only?)")
    else:
        remap = np.full(len(prims) + 1, -1)
        remap[roof] = np.arange(len(roof))
        label = remap[point_label]
        rprims = [prims[k] for k in roof]
        try:
            part22, h22, s22, faces, inside22 = _lod2(bid, xyz, label, rprims, fp, ground, z_cap)
            model.surfaces["2.2"] = s22
            best = (part22, h22, "2.2", inside22)
            face_prims = [index[faces[f].primitive_id] for f in range(len(faces))]
            face_prims = [int(remap[k]) for k in face_prims]
            part13, h13, s13, _ = _lod13(part22, face_prims, xyz, label, ground)
            if solid_is_closed(s13):
                model.surfaces["1.3"] = s13
        except Canceled:
            raise
        except (RoofReconError, ValueError, IndexError, ArithmeticError) as exc:
            faces = []
            reasons.append(f"LoD2.2 failed: {exc}")
    if "1.3" not in model.surfaces:
        model.surfaces["1.3"] = s12
    model.lod = best[2]
    model.status = "ok" if model.lod == "2.2" else "fallback"
    model.reason = "; ".join(reasons)
    roof_z = np.concatenate([s.ring[:, 2] for s in model.surfaces[model.lod] if s.semantic == ROOF])
    model.roof_z_min, model.roof_z_max = float(roof_z.min()), float(roof_z.max())
    model.roof_z_median = float(np.median(z_in))
    model.roof_shapes = tuple(sorted({f.roof_shape for f in faces}))
    # Fit quality on the roof points (primitive inliers) when there are any: trees and clutter
    # over a roof are not the model's error.
    scored = inside & (point_label >= 0) if np.any(inside & (point_label >= 0)) else inside
    face_inside = None if best[3] is None else [m[scored] for m in best[3]]
    zm = _roof_height_at(best[0], best[1], xyz[scored, :2], face_inside) if scored.any() else np.zeros(0)
    dz = (xyz[scored, 2] - zm)[np.isfinite(zm)] if len(zm) else zm
    model.rmse_m = float(np.sqrt(np.mean(dz ** 2))) if len(dz) else float("nan")
    return faces, model


def outlines_by_building(xy: np.ndarray, cluster_id: np.ndarray, outlines: Sequence[Polygon]) -> Dict[int, Polygon]:
    """Footprints for build_building_models from given outlines (cadastre, mask polygons): each
    outline goes to the cluster with most points inside it (outlines of one cluster are merged);
    an outline without points gets a new building id, so it is reported as a building without points."""
    xy = np.asarray(xy, dtype=np.float64).reshape(-1, 2)
    cluster_id = np.asarray(cluster_id).reshape(-1)
    inside_cluster = cluster_id >= 0
    next_id = int(cluster_id.max()) + 1 if inside_cluster.any() else 0
    parts: Dict[int, List[Polygon]] = defaultdict(list)
    for outline in outlines:  # loop over outlines, points tested in each one's bounding box
        outline = _largest_polygon(outline)
        if outline.is_empty:
            continue
        xmin, ymin, xmax, ymax = outline.bounds
        near = np.flatnonzero(inside_cluster & (xy[:, 0] >= xmin) & (xy[:, 0] <= xmax)
                              & (xy[:, 1] >= ymin) & (xy[:, 1] <= ymax))
        rings = [np.asarray(outline.exterior.coords)[:-1]] + [np.asarray(r.coords)[:-1] for r in outline.interiors]
        hits = cluster_id[near[points_in_rings(xy[near], rings)]] if len(near) else np.zeros(0, np.int64)
        if len(hits):
            parts[int(np.bincount(hits).argmax())].append(outline)
        else:
            parts[next_id].append(outline)
            next_id += 1
    return {b: _largest_polygon(unary_union(p)) for b, p in parts.items()}


def points_of_no_building(xyz: np.ndarray, cluster_id: np.ndarray, max_cells: int = 65536, cell_m: float = 8.0):
    """A function giving, for a building's points (M, 2), the plan positions of the cloud's points of
    no building (cluster_id < 0) in their box, or None when the input holds building points only.
    A courtyard shows them (ground, a tree), a void of the matching shows nothing. The points are
    bucketed in cells of cell_m, grown so that at most max_cells cells cover the cloud."""
    if not np.any(cluster_id < 0):
        return lambda xy: None
    # (a point without coordinates lies in no box)
    other = np.flatnonzero((cluster_id < 0) & np.isfinite(xyz[:, 0]) & np.isfinite(xyz[:, 1]))
    if len(other) == 0:
        return lambda xy: xyz[:0, :2]
    # Bucketed by grid cell (row-major) rather than sorted by x: keys below 2^16 are radix-sorted, and
    # a building's box is then a few runs of cells, one per cell row, instead of a whole x-slab.
    x, y = xyz[other, 0], xyz[other, 1]   # columns apart: reductions along a contiguous array are quick
    lo = np.array([x.min(), y.min()])
    extent = np.array([x.max(), y.max()]) - lo
    cell_m = max(cell_m, float(extent.max()) / (np.sqrt(max_cells) - 1))
    cols, rows = (extent // cell_m).astype(np.int64) + 1
    # (clipped: the scaling may round a point on the far edge one cell out)
    key = np.minimum(((y - lo[1]) * (1.0 / cell_m)).astype(np.int64), rows - 1) * cols + \
        np.minimum(((x - lo[0]) * (1.0 / cell_m)).astype(np.int64), cols - 1)
    order = other[np.argsort(key.astype(np.uint16) if rows * cols <= 65536 else key, kind="stable")]
    start = np.concatenate([[0], np.cumsum(np.bincount(key, minlength=rows * cols))])

    def near(box_xy: np.ndarray) -> np.ndarray:
        if len(box_xy) == 0:
            return xyz[:0, :2]
        blo, bhi = box_xy.min(axis=0), box_xy.max(axis=0)
        c0, r0 = np.clip(((blo - lo) * (1.0 / cell_m)).astype(np.int64), 0, [cols - 1, rows - 1])
        c1, r1 = np.clip(((bhi - lo) * (1.0 / cell_m)).astype(np.int64), 0, [cols - 1, rows - 1])
        first = np.arange(r0, r1 + 1) * cols
        sel = xyz[np.concatenate([order[i:j] for i, j in zip(start[first + c0], start[first + c1 + 1])]), :2]
        return sel[(sel[:, 0] >= blo[0]) & (sel[:, 0] <= bhi[0]) & (sel[:, 1] >= blo[1]) & (sel[:, 1] <= bhi[1])]
    return near


def points_by_building(cluster_id: np.ndarray) -> Dict[int, np.ndarray]:
    """{cluster id >= 0: indices of its points, ascending}. Only the building points are sorted (the
    cloud's others can be most of it), as 16-bit keys when the ids allow (a radix sort)."""
    inside = np.flatnonzero(cluster_id >= 0)
    cid = cluster_id[inside]
    small = len(cid) > 0 and int(cid.max()) < 65536
    order = inside[np.argsort(cid.astype(np.uint16) if small else cid, kind="stable")]
    cuts = np.flatnonzero(np.diff(cluster_id[order])) + 1
    return {int(cluster_id[g[0]]): g for g in split_at(order, cuts) if len(g)}


def build_building_models(xyz, cluster_id, primitive_id, primitives: Sequence[RoofPrimitive], dtm: Raster,
                          footprints: Optional[Dict[int, Polygon]] = None, alpha_m: Optional[float] = None,
                          progress: Progress = NO_PROGRESS) -> Tuple[List[RoofFace], List[BuildingModel]]:
    """Roof faces and one model per building (every cluster id >= 0 and every footprint key).

    xyz (N, 3); cluster_id and primitive_id (N,) as written by the earlier stages; footprints,
    when given (e.g. from the building mask), replace the alpha-shape outlines of the points. The
    points of no building (cluster_id < 0), when given, tell a courtyard (something seen in it) from
    a void of the matching (nothing seen: roofed over).
    """
    xyz = np.asarray(xyz, dtype=np.float64).reshape(-1, 3)
    cluster_id = np.asarray(cluster_id).reshape(-1)
    primitive_id = np.asarray(primitive_id).reshape(-1)
    if len(cluster_id) != len(xyz) or len(primitive_id) != len(xyz):
        raise RoofReconError(f"{len(xyz)} points but {len(cluster_id)} cluster ids and "
                             f"{len(primitive_id)} primitive ids")
    if alpha_m is not None and not alpha_m > 0:
        raise RoofReconError(f"Alpha must be positive, got {alpha_m}")
    footprints = footprints or {}
    groups = points_by_building(cluster_id)
    by_building = defaultdict(list)
    for p in primitives:
        by_building[int(p.building_id)].append(p)
    buildings = sorted(set(groups) | {int(k) for k in footprints})
    seen_near = points_of_no_building(xyz, cluster_id)
    if not buildings:
        progress.info("No buildings in the input: no models built")
    faces: List[RoofFace] = []
    models: List[BuildingModel] = []
    empty = np.zeros(0, np.int64)
    from rasterio import Env

    with Env():  # one GDAL environment for every roof's polygonizing (rasterio opens one per call otherwise)
        for n, bid in enumerate(buildings):
            progress.update(n / max(len(buildings), 1))
            idx = groups.get(bid, empty)
            try:
                f, m = _model_building(bid, xyz[idx], primitive_id[idx], by_building.get(bid, []), dtm,
                                       footprints.get(bid), alpha_m, seen_near(xyz[idx, :2]))
            except Canceled:
                raise
            except Exception as exc:  # one bad building must not stop the others
                f, m = [], BuildingModel(bid, "failed", f"model building failed: {exc}", "", n_points=len(idx))
            faces += f
            models.append(m)
    progress.update(1.0)
    return faces, models


def model_triangles(model: BuildingModel, lod: Optional[str] = None) -> np.ndarray:
    """(T, 3, 3) triangles of a model's solid at `lod` (default: its best LoD); empty when none."""
    surfaces = model.surfaces.get(lod or model.lod, [])
    if not surfaces:
        return np.zeros((0, 3, 3))
    return surfaces_triangles(surfaces)
