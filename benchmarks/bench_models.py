"""Benchmark of stages 7-8 (boundaries, topology, building models) on held-out synthetic scenes
and on real lidar from ../shared/data.

    PROJ_DATA=/usr/share/proj .venv/bin/python benchmarks/bench_models.py [--size 300] [--seed 101]
                                                                         [--only synthetic|lidar|pipeline]

Prints Markdown tables and writes bench_output/bench_models.json. Modes:
- "truth primitives": the scene's true clusters, plane labels and face parameters (stages 7-8 alone);
- "RANSAC primitives": the true clusters and roof shapes, primitives from fit_roof_primitives, on the
  raw points and on the points smoothed as the pipeline does (stage 2) before fitting and modelling;
- lidar (../shared/data): class-6 points clustered on a 1 m grid, RANSAC primitives, DTM from
  class 2; footprints scored against the BD TOPO / BAG outlines, and the class-6 points' own footprint
  too (class6_points_footprint_iou: the classification and the outlines disagree, so no model of these
  points can get much closer to the outlines than that), and the model-to-point RMSE without the
  points under higher ones (median_model_rmse_top_surface_m: lidar sees roofs under eaves and at the
  foot of walls, which no 2.5D roof can fit together with the roof above).
--only pipeline: the whole pipeline (core/pipeline.py) on the --size/--seed scene with its mask.
lod22_watertight (_obj): LoD2.2 solids passing the strict closed-shell check (core/models/shell_check.py)
as surfaces (GeoPackage, CityJSON) and as the OBJ's triangles, out of lod22_solids.
RANSAC runs with the thresholds "Fit roof primitives" uses by default: tightened for clouds whose
measured roof noise is below the satellite level (core/primitives/noise_level.py; roof_noise_m in the table).
"""
from __future__ import annotations

import argparse
import json
import os
import sys
import time
from collections import defaultdict
from typing import Optional

import numpy as np

REPO = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
sys.path.insert(0, os.path.join(REPO, ".build", "plugins"))
if not os.path.exists(os.path.join(REPO, ".build", "plugins", "roofrecon")):
    os.makedirs(os.path.join(REPO, ".build", "plugins"), exist_ok=True)
    os.symlink(REPO, os.path.join(REPO, ".build", "plugins", "roofrecon"))

from roofrecon.core.models.building_model import solid_is_closed  # noqa: E402
from roofrecon.core.point_cloud import CLUSTER_ID, PRIMITIVE_ID, ROOF_SHAPE, PointCloud  # noqa: E402
from roofrecon.core.models.building_solid import solid_problems  # noqa: E402
from roofrecon.core.models.shell_check import shell_check  # noqa: E402
from roofrecon.core.preparation.smoothing import median_filter_heights, moving_least_squares  # noqa: E402
from roofrecon.core.primitives.types import RoofPrimitive, plane_slope_azimuth  # noqa: E402


def _iou(a, b) -> float:
    if a.is_empty or b.is_empty:
        return 0.0
    return float(a.intersection(b).area / a.union(b).area)


def dsm_error(models, truth_dsm, truth_mask) -> dict:
    """Models rendered on the truth grid: |model DSM - truth DSM| over true building cells."""
    from roofrecon.core.models.building_model import model_triangles
    from roofrecon.core.evaluation.rasterize import rasterize_building_ids

    tri = [model_triangles(m) for m in models if m.lod]
    tri = np.concatenate([t for t in tri if len(t)]) if tri else np.zeros((0, 3, 3))
    dsm, _ = rasterize_building_ids(tri, truth_dsm.transform, truth_dsm.shape)
    cells = (truth_mask.array > 0) & np.isfinite(dsm)
    err = np.abs(dsm[cells] - truth_dsm.array[cells])
    return {"dsm_rmse_m": float(np.sqrt(np.mean(err ** 2))) if len(err) else None,
            "dsm_le68_m": float(np.percentile(err, 68)) if len(err) else None}


def face_fit(faces, prims, xyz, cid, pid, exclude=None):
    """Per roof face: vertical RMSE of the labelled points inside it (but `exclude`) to the face, the
    same RMSE of its primitive's own inliers (the face is good when the first is within the second),
    its building and the height differences of the points inside."""
    from roofrecon.core.models.triangulation import points_in_rings

    by_id = {p.primitive_id: p for p in prims}
    scored = (pid >= 0) if exclude is None else (pid >= 0) & ~exclude
    order = np.argsort(cid, kind="stable")
    ids, starts = np.unique(cid[order], return_index=True)
    groups = dict(zip(ids.tolist(), np.split(order, starts[1:])))
    out = []
    for f in faces:  # loop over faces
        prim = by_id[f.primitive_id]
        idx = groups.get(f.building_id, np.zeros(0, np.int64))
        idx = idx[scored[idx]]
        rings = [np.asarray(f.polygon.exterior.coords)[:-1, :2]] + \
            [np.asarray(r.coords)[:-1, :2] for r in f.polygon.interiors]
        inside = idx[points_in_rings(xyz[idx, :2], rings)]
        own = np.flatnonzero(pid == prim.primitive_id)
        dz_in = xyz[inside, 2] - prim.height_at(xyz[inside, :2])
        dz_own = xyz[own, 2] - prim.height_at(xyz[own, :2])
        dz_in, dz_own = dz_in[np.isfinite(dz_in)], dz_own[np.isfinite(dz_own)]
        if len(dz_in) and len(dz_own):
            out.append((float(np.sqrt(np.mean(dz_in ** 2))), float(np.sqrt(np.mean(dz_own ** 2))),
                        f.building_id, dz_in))
    return out


def faces_within_share(fit) -> Optional[float]:
    """Share of faces whose points fit them within their primitive's own RMSE (+10 %, +2 cm)."""
    return float(np.mean([a <= 1.1 * b + 0.02 for a, b, _, _ in fit])) if fit else None


def under_higher_points(xyz, cid, pid, radius_m: float = 0.3, rise_m: float = 1.0) -> np.ndarray:
    """Labelled points with a labelled point of their building more than rise_m higher within radius_m
    in plan (core's under_higher_points): lidar sees roofs under eaves and at the foot of walls, where
    no 2.5D roof (one height per plan position, as LoD2.2 and any satellite DSM) can meet both."""
    from roofrecon.core.models.roof_topology import under_higher_points as under

    out = np.zeros(len(xyz), bool)
    sel = np.flatnonzero(pid >= 0)
    out[sel] = under(xyz[sel], radius_m, rise_m, group=cid[sel])
    return out


def top_surface_fit(faces, prims, xyz, cid, pid) -> dict:
    """Faces within their primitive's RMSE, and the median over buildings of the model-to-point
    height RMSE, without the points under higher ones (under_higher_points): what a 2.5D model can
    be measured against."""
    fit = face_fit(faces, prims, xyz, cid, pid, exclude=under_higher_points(xyz, cid, pid))
    dz = defaultdict(list)
    for _, _, building, d in fit:
        dz[building].append(d)
    rmse = [float(np.sqrt(np.mean(np.concatenate(v) ** 2))) for v in dz.values()]
    return {"face_within_primitive_rmse_share_top_surface": faces_within_share(fit),
            "median_model_rmse_top_surface_m": float(np.median(rmse)) if rmse else None}


def watertight_counts(models) -> dict:
    """LoD2.2 solids, and how many pass the strict closed-shell check of mesh tools (vertices welded
    at 1 mm, every edge in exactly two faces, once each way) as the surfaces the GeoPackage and
    CityJSON store, and as the OBJ's triangles."""
    from roofrecon.core.models.building_model import model_triangles

    lod22 = [m for m in models if "2.2" in m.surfaces]
    return {"lod22_solids": len(lod22),
            "lod22_watertight": sum(shell_check(m.surfaces["2.2"]).closed for m in lod22),
            "lod22_watertight_obj": sum(shell_check(model_triangles(m, "2.2")).closed for m in lod22)}


def score(faces, models, prims, truth_footprints, seconds, points=None) -> dict:
    fit = face_fit(faces, prims, *points) if points is not None else []
    closed = [solid_is_closed(m.surfaces[m.lod]) for m in models if m.lod]
    closed_all = [solid_is_closed(s) for m in models for s in m.surfaces.values()]
    valid = [not solid_problems(m.surfaces[m.lod]) for m in models if m.lod]
    ious = [_iou(m.footprint, truth_footprints[m.building_id]) for m in models if m.building_id in truth_footprints]
    rmse = [m.rmse_m for m in models if np.isfinite(m.rmse_m)]
    return {"buildings": len(models), "ok": sum(m.status == "ok" for m in models),
            "fallback": sum(m.status == "fallback" for m in models),
            "failed": sum(m.status == "failed" for m in models),
            "closed_share": float(np.mean(closed)) if closed else 0.0,
            "closed_share_all_lods": float(np.mean(closed_all)) if closed_all else 0.0,
            "valid_share": float(np.mean(valid)) if valid else 0.0,
            "faces": len(faces), "face_within_primitive_rmse_share": faces_within_share(fit),
            "median_face_rmse_m": float(np.median([a for a, _, _, _ in fit])) if fit else None,
            "median_model_rmse_m": float(np.median(rmse)) if rmse else None,
            "median_footprint_iou": float(np.median(ious)) if ious else None,
            "footprint_iou_ge_085_share": float(np.mean(np.array(ious) >= 0.85)) if ious else None,
            **watertight_counts(models), "seconds": seconds}


def truth_primitives(scene):
    prims = []
    for b in scene.buildings:
        for f in b.faces:
            params = {k: np.asarray(v) if np.ndim(v) else v for k, v in f["params"].items()}
            slope, az = plane_slope_azimuth(params["normal"]) if f["kind"] == "plane" else (0.0, 0.0)
            prims.append(RoofPrimitive(int(f["plane_id"]), b.building_id, f["kind"], int(f["roof_shape"]),
                                       params, 0, 0.0, slope_deg=slope, azimuth_deg=az))
    return prims


def smoothed_as_the_pipeline(xyz: np.ndarray, cid: np.ndarray, roof: Optional[np.ndarray] = None) -> np.ndarray:
    """Stage 2 as the pipeline runs it (*Smooth roofs*) on the roof points (default: the building
    points, cid >= 0): moving least squares, then the median filter."""
    smoothed = xyz.copy()
    roof = cid >= 0 if roof is None else roof
    if roof.any():
        smoothed[roof] = median_filter_heights(moving_least_squares(xyz[roof], cluster_id=cid[roof]),
                                               cluster_id=cid[roof])
    return smoothed


def primitives_and_models(xyz, rgb, cid, shape, dtm, seed: int, primitives=None, primitive_id=None):
    """core/pipeline.py from 'Fit roof primitives' on (or from 'Build 3D models', given primitives) on known
    clusters and roof shapes: (state, {stage key: (wall s, CPU s)})."""
    from contextlib import contextmanager

    from roofrecon.core.pipeline import PipelineConfig, PipelineState, run_stages, stages_from

    cloud = PointCloud(xyz, rgb).with_dimension(CLUSTER_ID, cid).with_dimension(ROOF_SHAPE, shape)
    state = PipelineState(cloud, dtm=dtm, n_input=len(cloud))
    if primitives is not None:
        state.cloud, state.primitives = cloud.with_dimension(PRIMITIVE_ID, primitive_id), list(primitives)
    times = {}

    @contextmanager
    def timed(stage):
        t, cpu = time.perf_counter(), time.process_time()
        yield
        times[stage.key] = (time.perf_counter() - t, time.process_time() - cpu)

    run_stages(state, PipelineConfig(seed=seed), stages_from("models" if primitives is not None else "primitives"),
               stage_context=timed)
    return state, times


def synthetic(args) -> list:
    from roofrecon.core.synthetic.scene import TRUTH_BUILDING_ID, TRUTH_PLANE_ID, TRUTH_ROOF_SHAPE, generate_scene

    rows = []
    scene = generate_scene(seed=args.seed, size_m=args.size, density_per_m2=6.0, noise_rms_m=0.4)
    cloud = scene.cloud
    cid = cloud.extra[TRUTH_BUILDING_ID].astype(np.int32)
    truth_fp = {b.building_id: b.footprint for b in scene.buildings}
    # Truth primitives: labels from the true faces (and each primitive's rmse measured on its points).
    prims = truth_primitives(scene)
    pid = np.where(cid >= 0, cloud.extra[TRUTH_PLANE_ID], -1).astype(np.int32)
    for p in prims:
        sel = pid == p.primitive_id
        p.n_inliers = int(sel.sum())
        p.rmse_m = float(np.sqrt(np.mean(p.distance(cloud.xyz[sel]) ** 2))) if sel.any() else 0.0
    state, times = primitives_and_models(cloud.xyz, cloud.rgb, cid, cloud.extra[TRUTH_ROOF_SHAPE].astype(np.uint8),
                                         scene.truth_dtm, args.seed, prims, pid)
    faces, models = state.faces, state.models
    seconds, cpu = times["models"]
    row = score(faces, models, prims, truth_fp, seconds, (cloud.xyz, cid, pid))
    row["cpu_seconds"] = cpu
    row.update(dsm_error(models, scene.truth_dsm, scene.truth_mask))
    rows.append(("synthetic, truth primitives", row))
    shape = cloud.extra[TRUTH_ROOF_SHAPE].astype(np.uint8)
    smoothed = smoothed_as_the_pipeline(cloud.xyz, cid)
    for name, xyz in (("synthetic, RANSAC primitives (raw points)", cloud.xyz),
                      ("synthetic, RANSAC primitives (smoothed points, as the pipeline)", smoothed)):
        state, times = primitives_and_models(xyz, cloud.rgb, cid, shape, scene.truth_dtm, args.seed)
        faces, models, prims = state.faces, state.models, state.primitives
        pid = state.cloud.extra[PRIMITIVE_ID]
        seconds, cpu = times["models"]
        row = score(faces, models, prims, truth_fp, seconds, (xyz, cid, pid))
        row["cpu_seconds"] = cpu
        row["ransac_seconds"] = times["primitives"][0]
        row["roof_noise_m"], row["inlier_threshold_m"] = state.roof_noise_m, state.ransac_parameters.distance_threshold_m
        row.update(dsm_error(models, scene.truth_dsm, scene.truth_mask))
        rows.append((name, row))
    return rows


def pipeline(args) -> list:
    """The whole pipeline (core/pipeline.py, as "Reconstruct buildings") on the --size, --seed scene
    with its imperfect mask: its models scored like the others (the watertight counts above all)."""
    from roofrecon.core.pipeline import PipelineConfig, reconstruct_buildings
    from roofrecon.core.synthetic.scene import generate_scene

    scene = generate_scene(seed=args.seed, size_m=args.size, density_per_m2=6.0, noise_rms_m=0.4)
    t = time.perf_counter()
    state = reconstruct_buildings(scene.cloud, scene.building_mask, PipelineConfig(seed=args.seed))
    row = score(state.faces, state.models, state.primitives, {}, time.perf_counter() - t)
    return [(f"synthetic {args.size:g} m, whole pipeline", row)]


LIDAR = (  # (name, laz under ../shared/data, reference outlines or None)
    ("lidar IGN LiDAR HD", "ign_lidarhd_rgb/870000_6618000.subset.postValidation.laz",
     "ign_lidarhd_rgb/870000_6618000.subset.postIA.shp"),
    ("lidar IGN St Barth", "ign_st_barth/St_Barth_RGAF09_UTM20N_IGN_1988_SB_subset_100m.laz", None),
    ("lidar AHN Amsterdam 1", "ahn_amsterdam/ahn_2386_9702.laz", "ahn_amsterdam/bag_buildings_demo.csv"),
    ("lidar AHN Amsterdam 2", "ahn_amsterdam/ahn_2397_9705.laz", "ahn_amsterdam/bag_buildings_demo.csv"),
)


def _lidar_inputs(cloud):
    """DTM from class 2 (nearest), clusters = connected 1 m cells of class-6 points (>= 100 points)."""
    from scipy import ndimage
    from scipy.interpolate import griddata

    from roofrecon.core.raster import Raster, grid_for_bounds

    xyz = cloud.xyz
    transform, shape = grid_for_bounds(xyz[:, 0].min(), xyz[:, 1].min(), xyz[:, 0].max(), xyz[:, 1].max(), 0.5)
    dtm = Raster(np.zeros(shape, np.float32), transform, cloud.crs_wkt, -9999.0)
    cx, cy = dtm.cell_centers()
    g = xyz[cloud.classification == 2]
    dtm.array[:] = griddata(g[:, :2], g[:, 2], (cx, cy), method="nearest").astype(np.float32)
    bld = np.flatnonzero(cloud.classification == 6)
    ij = np.floor((xyz[bld, :2] - xyz[bld, :2].min(axis=0)) / 1.0).astype(int)
    occ = np.zeros(ij.max(axis=0) + 1, bool)
    occ[ij[:, 0], ij[:, 1]] = True
    comp, _ = ndimage.label(occ)
    cid = np.full(len(xyz), -1, np.int32)
    cid[bld] = comp[ij[:, 0], ij[:, 1]] - 1
    sizes = np.bincount(cid[cid >= 0])
    cid[(cid >= 0) & (sizes[np.maximum(cid, 0)] < 100)] = -1
    return dtm, cid


def points_footprint(xy: np.ndarray, cell_m: float = 0.5):
    """The plan area the points themselves cover: occupied cells, closed over two cells, holes filled."""
    from rasterio import features
    from rasterio.transform import from_origin
    from scipy import ndimage
    from shapely.geometry import shape
    from shapely.ops import unary_union

    lo = xy.min(axis=0) - 3 * cell_m  # a margin, so that the closing does not touch the grid edge
    ij = np.floor((xy - lo) / cell_m).astype(np.int64)
    occupied = np.zeros(ij.max(axis=0) + 4, bool)
    occupied[ij[:, 0], ij[:, 1]] = True
    occupied = ndimage.binary_fill_holes(ndimage.binary_closing(occupied, np.ones((3, 3), bool), iterations=2))
    transform = from_origin(lo[0], lo[1] + occupied.shape[1] * cell_m, cell_m, cell_m)
    return unary_union([shape(g) for g, v in features.shapes(occupied.T[::-1].astype(np.uint8), transform=transform)
                        if v == 1])


def lidar(args) -> list:
    from shapely.geometry import box
    from shapely.ops import unary_union

    from lidar_reference import reference_outlines
    from roofrecon.core.io.point_cloud_io import read_point_cloud

    data = os.path.join(os.path.dirname(REPO), "shared", "data")
    rows = []
    for name, laz, ref in LIDAR:
        if not os.path.isfile(os.path.join(data, laz)):
            continue
        cloud = read_point_cloud(os.path.join(data, laz), require_crs=False)
        dtm, cid = _lidar_inputs(cloud)
        state, times = primitives_and_models(cloud.xyz, cloud.rgb, cid, np.ones(len(cloud), np.uint8), dtm, args.seed)
        faces, models, prims = state.faces, state.models, state.primitives
        pid = state.cloud.extra[PRIMITIVE_ID]
        (seconds, cpu), t_fit = times["models"], times["primitives"][0]
        noise, params = state.roof_noise_m, state.ransac_parameters
        extent = box(cloud.xyz[:, 0].min(), cloud.xyz[:, 1].min(), cloud.xyz[:, 0].max(), cloud.xyz[:, 1].max())
        truth = [t.intersection(extent) for t in reference_outlines(os.path.join(data, ref) if ref else None)
                 if t.intersects(extent)]
        matched = {}
        for m in models:  # the reference outlines a model overlaps, merged (clusters join terraced houses)
            hits = [t for t in truth if t.intersection(m.footprint).area > 0.3 * t.area]
            if hits:
                matched[m.building_id] = unary_union(hits)
        row = score(faces, models, prims, matched, seconds, (cloud.xyz, cid, pid))
        row.update(top_surface_fit(faces, prims, cloud.xyz, cid, pid))
        row["ransac_seconds"] = t_fit
        row["cpu_seconds"] = cpu
        row["roof_noise_m"], row["inlier_threshold_m"] = noise, params.distance_threshold_m
        if truth:
            modelled, outlined = unary_union([m.footprint for m in models if not m.footprint.is_empty]), unary_union(truth)
            row["scene_footprint_iou"] = _iou(modelled, outlined)
            # The outlines are drawn at the walls, the models at the roof's edge (eaves, annexes the
            # map leaves out): coverage of the outlines and model area beyond them tell the two apart.
            row["outline_covered_share"] = float(outlined.intersection(modelled).area / outlined.area)
            row["model_beyond_outline_share"] = float(modelled.difference(outlined).area / max(modelled.area, 1e-9))
            # what the input allows: the class-6 points' own footprint against the same outlines
            row["class6_points_footprint_iou"] = _iou(points_footprint(cloud.xyz[cid >= 0, :2]), outlined)
        rows.append((name + ", RANSAC primitives", row))
    return rows


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--size", type=float, default=150.0)
    ap.add_argument("--seed", type=int, default=101)
    ap.add_argument("--only", choices=("synthetic", "lidar", "pipeline"), default=None,
                    help="pipeline: the whole pipeline on the synthetic scene (not run by default)")
    args = ap.parse_args()
    rows = pipeline(args) if args.only == "pipeline" else \
        (synthetic(args) if args.only != "lidar" else []) + (lidar(args) if args.only != "synthetic" else [])
    keys = ["buildings", "ok", "fallback", "failed", "closed_share", "closed_share_all_lods", "valid_share",
            "lod22_solids", "lod22_watertight", "lod22_watertight_obj", "faces",
            "face_within_primitive_rmse_share", "face_within_primitive_rmse_share_top_surface", "median_face_rmse_m", "median_model_rmse_m", "median_model_rmse_top_surface_m",
            "median_footprint_iou", "footprint_iou_ge_085_share", "scene_footprint_iou", "outline_covered_share",
            "model_beyond_outline_share", "class6_points_footprint_iou", "dsm_rmse_m",
            "roof_noise_m", "inlier_threshold_m",
            "dsm_le68_m", "seconds", "cpu_seconds"]
    print("| scene | " + " | ".join(keys) + " |")
    print("|---" * (len(keys) + 1) + "|")
    for name, r in rows:
        cells = [("-" if r.get(k) is None else f"{r[k]:.3f}" if isinstance(r[k], float) else str(r[k])) for k in keys]
        print(f"| {name} | " + " | ".join(cells) + " |")
    os.makedirs(os.path.join(REPO, "bench_output"), exist_ok=True)
    with open(os.path.join(REPO, "bench_output", "bench_models.json"), "w") as f:
        json.dump({name: r for name, r in rows}, f, indent=1)


if __name__ == "__main__":
    main()
