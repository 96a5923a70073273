"""Stage 6: fit roof primitives per building, choosing the fitter by the points' roof shape.

Points labelled flat/sloped go to multi-cue hierarchical RANSAC (or a baseline); cylindrical and
spherical points go to curved RANSAC first and whatever it rejects joins the planar path.
"""
from __future__ import annotations

import time
from dataclasses import replace
from typing import Dict, List, Optional, Tuple

import numpy as np

from .curved_or_planar import CURVED_MIN_CONFIDENCE, DOME_MIN_ROUNDNESS, PLANES_MIN_SHARE, plan_roundness
from .curved_ransac import curved_min_points, curved_ransac
from ..errors import RoofReconError
from .hierarchical_ransac import PlaneSegmentation, hierarchical_ransac
from .multicue_ransac import fit_plane_svd
from ..neighbourhood import estimate_normals
from .types import CYLINDER, PLANE, SPHERE, RoofPrimitive, plane_slope_azimuth
from ..progress import NO_PROGRESS, Progress
from .parameters import RansacParameters
from .region_growing import LOOSE, STRICT, region_growing

__all__ = ["METHODS", "RansacParameters", "fit_roof_primitives", "fitted_roof_shape"]

# hierarchical: the paper's method; multicue: the same on level 0 only; plain: W = 1, level 0 only;
# region_growing (loose thresholds) and region_growing_strict: the PCL-style baseline.
METHODS = ("hierarchical", "multicue", "plain", "region_growing", "region_growing_strict")
FLAT, SLOPED, CYLINDRICAL, SPHERICAL, SHAPE_NONE = 0, 1, 2, 3, 255
# Planes explain a curved primitive's points clearly better when they fit this share of them at an
# RMSE under this ratio x the curved fit's.
PLANES_CLEARLY_BETTER_SHARE = 0.8
PLANES_CLEARLY_BETTER_RATIO = 0.5


def fit_roof_primitives(xyz: np.ndarray, cluster_id: np.ndarray, roof_shape: np.ndarray,
                        rgb: Optional[np.ndarray] = None, normals: Optional[np.ndarray] = None,
                        params: RansacParameters = RansacParameters(), seed: int = 0,
                        method: str = "hierarchical", progress: Progress = NO_PROGRESS,
                        building_keys: Optional[Dict[int, int]] = None,
                        roof_shape_prob: Optional[np.ndarray] = None) -> Tuple[np.ndarray, List[RoofPrimitive]]:
    """primitive_id per point (int32, -1 = none) and the primitives of all buildings.

    building_id = cluster_id; primitive ids are unique over the scene. Each building is seeded
    from (seed, its key), so results do not depend on which other buildings are present; the key is
    the building id unless `building_keys` gives one that does not depend on how clusters were
    numbered either (tiles number the same building differently). `roof_shape_prob`, the network's
    probability of each point's label, is the prior of the curved-or-planar choice.
    """
    xyz, cluster_id, roof_shape, rgb, normals = _checked(xyz, cluster_id, roof_shape, rgb, normals, method)
    primitive_id = np.full(len(xyz), -1, np.int32)
    primitives: List[RoofPrimitive] = []
    usable = (cluster_id >= 0) & (roof_shape <= SPHERICAL) & np.isfinite(xyz).all(axis=1)
    buildings, members = np.unique(cluster_id[usable], return_inverse=True)
    order = np.argsort(members.reshape(-1), kind="stable")
    bounds = np.cumsum(np.bincount(members.reshape(-1), minlength=len(buildings)))
    usable_idx = np.flatnonzero(usable)[order]
    slow = 0
    for i, building in enumerate(buildings):
        progress.update(i / max(len(buildings), 1))  # cancel works between buildings
        idx = usable_idx[(bounds[i - 1] if i else 0):bounds[i]]
        if len(idx) < max(params.min_points, 3):
            continue
        key = building if building_keys is None else building_keys[int(building)]
        b_seed = int(np.random.SeedSequence([int(seed), int(key)]).generate_state(1)[0])
        start = time.monotonic()
        found = fit_building(xyz[idx], roof_shape[idx], None if rgb is None else rgb[idx],
                             None if normals is None else normals[idx], params, b_seed, method,
                             None if roof_shape_prob is None else roof_shape_prob[idx])
        if time.monotonic() - start > params.max_seconds_per_building:
            slow += 1
        for labels_local, prim in found:
            prim.primitive_id = len(primitives)
            prim.building_id = int(building)
            primitive_id[idx[labels_local]] = prim.primitive_id
            primitives.append(prim)
    if slow:
        progress.info(f"{slow} building(s) reached the time limit of {params.max_seconds_per_building:g} s; "
                      "their remaining points were left unfitted")
    progress.update(1.0)
    return primitive_id, primitives


def fit_building(xyz, roof_shape, rgb, normals, params: RansacParameters, seed: int, method: str,
                 prob: Optional[np.ndarray] = None):
    """[(point indices, RoofPrimitive)] of one building (ids filled in by the caller).

    As the paper, each roof shape is fitted on its own points: curved first, then flat points with
    near-horizontal planes and sloped points with tilted ones (with the flat points too when the flat
    pass could not explain most of them); last, what the curved fit rejected, with planes of any slope.
    A curved primitive whose points planes explain clearly better becomes those planes, and so does a
    sphere whose points do not cover a disc in plan (a rounded hip or gable), and a cylinder the
    network doubts (`prob`) whose points planes mostly hold; the evidence and the choice are recorded
    in the primitive's `extra`.
    """
    centre = xyz.mean(axis=0)
    local = xyz - centre  # float32 scoring stays precise at UTM offsets
    found = []
    replaced = []  # planes of the points a curved fit claimed but planes explain better
    free = np.zeros(len(xyz), bool)  # points rejected by an earlier fit
    curved_normals = normals
    curved_rows = np.flatnonzero((roof_shape == CYLINDRICAL) | (roof_shape == SPHERICAL))
    if curved_normals is None and len(curved_rows):  # only the curved points' normals are used
        curved_normals = np.full((len(xyz), 3), np.nan)
        curved_normals[curved_rows] = estimate_normals(local, params.normal_neighbours, rows=curved_rows)
    for shape, kind in ((CYLINDRICAL, CYLINDER), (SPHERICAL, SPHERE)):
        idx = np.flatnonzero(roof_shape == shape)
        if len(idx) < params.min_points:
            free[idx] = True
            continue
        labels, fitted = curved_ransac(local[idx], curved_normals[idx], kind, params, seed + shape,
                                       weighted=method != "plain")
        free[idx[labels < 0]] = True  # rejected by the curved fit: back to the planar path
        for k, p in enumerate(fitted):
            members = idx[labels == k]
            seg, evidence = planar_alternative(local[members], kind, p, None if prob is None else prob[members],
                                               params, seed + shape + k, method)
            if seg is None:
                found.append((members, _curved_primitive(kind, shape, p, centre, len(members), evidence)))
                continue
            free[members[seg.labels < 0]] = True
            for j in range(len(seg.normals)):
                part = members[seg.labels == j]
                plane = _plane_primitive(seg, j, local[part], centre, planar_shape(seg.normals[j], params))
                plane.extra = {"replaces": kind, **evidence}
                replaced.append((part, plane))
    curved_rejects = free.copy()
    # planes on what the curved fit rejected need the share a second vault or dome needs: a real
    # planar part taken for curved is large, the smeared eaves of a vault are slivers
    curved = (roof_shape == CYLINDRICAL) | (roof_shape == SPHERICAL)
    rejects_params = replace(params, min_points=curved_min_points(local[curved, :2], params))
    passes = ((FLAT, roof_shape == FLAT, (0.0, params.flat_max_slope_deg), params),
              (SLOPED, roof_shape == SLOPED, (params.sloped_min_slope_deg, params.max_slope_deg), params),
              (None, curved_rejects, (0.0, params.max_slope_deg), rejects_params))
    for shape, use, slope_range, pass_params in passes:
        # flat points the flat pass rejects are parapets, furniture and smeared edges, unless most
        # were rejected: then the roof was taken for flat and all its flat points are tried as sloped
        # (the few planes the flat pass kept are slabs on rounded ridges, so they are dropped)
        flat = roof_shape == FLAT
        retry = shape == SLOPED and np.sum(free & flat) > 0.5 * max(np.sum(flat), 1)
        if retry:
            found = [(m, p) for m, p in found if p.kind != PLANE]  # the planes so far are the flat pass's
            free[flat] = True
        idx = np.flatnonzero(use | (free & flat & retry))
        if len(idx) < max(pass_params.min_points, 3):
            free[idx] = True
            continue
        bridge = local[np.concatenate([m for m, p in found if p.kind != PLANE] or [np.zeros(0, int)]), :2]
        seg = segment_planes(local[idx], None if rgb is None else rgb[idx],
                             None if normals is None else normals[idx], pass_params, seed + len(found) + 7,
                             method, slope_range, bridge)
        free[idx[seg.labels < 0]] = True
        for k in range(len(seg.normals)):
            members = idx[seg.labels == k]
            free[members] = False
            # the flat pass's refit may tilt a drooping flat roof past its limit: still flat
            shape_k = FLAT if shape == FLAT else planar_shape(seg.normals[k], params)
            found.append((members, _plane_primitive(seg, k, local[members], centre, shape_k)))
    return found + replaced


def fitted_roof_shape(roof_shape: np.ndarray, primitive_id: np.ndarray, primitives) -> np.ndarray:
    """Per point, the network's roof shape, but the fitted primitive's where the fit chose the other
    family (curved against planar): a rounded hip the network called a dome is sloped planes. Flat
    against sloped stays the network's: relabelling by the fitted plane's slope helped on synthetic
    scenes and hurt on real lidar (St Barth, low-pitched roofs fitted at 1-3 degrees: 0.75 -> 0.54)."""
    out = np.asarray(roof_shape).copy()
    if not primitives:
        return out
    ids = np.array([p.primitive_id for p in primitives], np.int64)
    shape_of = np.zeros(int(ids.max()) + 1, out.dtype)
    shape_of[ids] = [p.roof_shape for p in primitives]
    pid = np.asarray(primitive_id)
    fitted = np.flatnonzero((pid >= 0) & (pid < len(shape_of)))
    fit_shape = shape_of[pid[fitted]]
    curved = np.array([CYLINDRICAL, SPHERICAL])
    other_family = np.isin(out[fitted], curved) != np.isin(fit_shape, curved)
    out[fitted[other_family]] = fit_shape[other_family]
    return out


def planar_shape(normal, params: RansacParameters) -> int:
    """FLAT or SLOPED by a plane's slope, whichever pass found it (the network may call a flat roof
    sloped); the flat pass's own limit, which allows for the tilt noise gives a flat roof's plane."""
    return FLAT if plane_slope_azimuth(normal)[0] < params.flat_max_slope_deg else SLOPED


def planar_alternative(xyz, kind: Optional[str], curved: Dict[str, object], prob: Optional[np.ndarray],
                       params: RansacParameters, seed: int, method: str):
    """(the planes that replace a curved primitive, or None; the evidence and the choice, for its
    `extra`). The planes RANSAC finds on its points replace it when planes explain them clearly
    better, when a sphere's points do not cover a disc in plan, or when the network doubts a
    cylinder (`prob`: its points' probabilities) and planes hold most of its points."""
    evidence = {} if prob is None else {"network_probability": float(np.mean(prob))}
    if kind == SPHERE:
        evidence["plan_roundness"] = plan_roundness(xyz[:, :2], curved["center"])
    seg = segment_planes(xyz, None, None, params, seed, method, (0.0, params.max_slope_deg))
    evidence["planes_share"] = float(np.mean(seg.labels >= 0)) if len(xyz) else 0.0
    if len(seg.normals):
        evidence["planes_rmse_ratio"] = segmentation_rmse(xyz, seg) / max(float(curved["rmse_m"]), 1e-9)
    reason = planar_reason(kind, evidence)
    evidence["choice"] = kind if reason is None else f"planes ({reason})"
    return (None if reason is None else seg), evidence


def planar_reason(kind: Optional[str], evidence: Dict[str, float]) -> Optional[str]:
    """Why planes replace the curved primitive, None if they do not.

    Under satellite noise a sphere fits a hip roof about as well as its planes do, and a dome is
    faceted by planes no better than the sphere fits it; lidar sees a hip's faces to a few
    centimetres, which no sphere matches (clearly better). A doubted cylinder's planes stand when they
    hold most of its points; their RMSE is recorded but does not decide: a vault faceted by planes
    fits 1.0-2.0x worse than its cylinder, a gable rounded by the matching window 0.8-1.7x
    (robustness scenes, training presets)."""
    if "planes_rmse_ratio" not in evidence:
        return None  # no plane found
    if evidence.get("plan_roundness", 1.0) < DOME_MIN_ROUNDNESS:
        return "not round in plan"
    if kind == CYLINDER and evidence.get("network_probability", 1.0) < CURVED_MIN_CONFIDENCE \
            and evidence["planes_share"] >= PLANES_MIN_SHARE:
        return "the network doubts it"
    if evidence["planes_share"] >= PLANES_CLEARLY_BETTER_SHARE and \
            evidence["planes_rmse_ratio"] < PLANES_CLEARLY_BETTER_RATIO:
        return "they fit it better"
    return None


def planes_explain_better(xyz, curved_rmse_m: float, params: RansacParameters, seed: int,
                          method: str) -> Optional[PlaneSegmentation]:
    """The plane segmentation of a curved primitive's points when planes explain them clearly better,
    else None (planar_alternative without the prior and the plan test)."""
    return planar_alternative(xyz, None, {"rmse_m": curved_rmse_m}, None, params, seed, method)[0]


def segmentation_rmse(xyz, seg: PlaneSegmentation) -> float:
    """RMS distance of the fitted points to their planes (NaN when none is fitted)."""
    fitted = seg.labels >= 0
    if not fitted.any():
        return float("nan")
    lab = seg.labels[fitted]
    d = np.einsum("ij,ij->i", xyz[fitted], np.asarray(seg.normals)[lab]) + np.asarray(seg.offsets)[lab]
    return float(np.sqrt(np.mean(d * d)))


def segment_planes(xyz, rgb, normals, params: RansacParameters, seed: int, method: str,
                   slope_range_deg=None, bridge_xy=None) -> PlaneSegmentation:
    """Plane segmentation of planar points by the chosen method."""
    if method == "hierarchical":
        return hierarchical_ransac(xyz, rgb, normals, params, seed, slope_range_deg=slope_range_deg,
                                   bridge_xy=bridge_xy)
    if method == "multicue":
        return hierarchical_ransac(xyz, rgb, normals, params, seed, levels=1, slope_range_deg=slope_range_deg,
                                   bridge_xy=bridge_xy)
    if method == "plain":
        return hierarchical_ransac(xyz, None, None, params, seed, weighted=False, levels=1,
                                   slope_range_deg=slope_range_deg, bridge_xy=bridge_xy)
    labels = region_growing(xyz, LOOSE if method == "region_growing" else STRICT, params.min_points,
                            normals, params.max_seconds_per_building)
    k = int(labels.max()) + 1
    planes = [fit_plane_svd(xyz[labels == j]) for j in range(k)]
    return PlaneSegmentation(labels, np.array([p[0] for p in planes]).reshape(-1, 3),
                             np.array([p[1] for p in planes]), np.zeros(k, np.int64))


def _plane_primitive(seg: PlaneSegmentation, k: int, local, centre, shape: int) -> RoofPrimitive:
    n = seg.normals[k]
    d_local = float(seg.offsets[k])
    rmse = float(np.sqrt(np.mean((local @ n + d_local) ** 2)))
    slope, azimuth = plane_slope_azimuth(n)
    return RoofPrimitive(-1, -1, PLANE, shape, {"normal": n.copy(), "d": d_local - float(n @ centre)},
                         len(local), rmse, int(seg.levels[k]), slope, azimuth)


def _curved_primitive(kind, shape, p, centre, n_inliers, evidence) -> RoofPrimitive:
    rmse = float(p.pop("rmse_m"))
    if kind == CYLINDER:
        p["axis_point"] = p["axis_point"] + centre
        slope = float(np.degrees(np.arcsin(min(abs(p["axis_dir"][2]), 1.0))))  # of the axis
        azimuth = float(np.degrees(np.arctan2(p["axis_dir"][0], p["axis_dir"][1])) % 180.0)
    else:
        p["center"] = p["center"] + centre
        slope, azimuth = 0.0, 0.0
    return RoofPrimitive(-1, -1, kind, shape, p, n_inliers, rmse, 0, slope, azimuth, dict(evidence))


def _checked(xyz, cluster_id, roof_shape, rgb, normals, method):
    if method not in METHODS:
        raise RoofReconError(f"Unknown primitive fitting method {method!r}; use one of {', '.join(METHODS)}")
    xyz = np.asarray(xyz, dtype=np.float64)
    if xyz.ndim != 2 or xyz.shape[1] != 3:
        raise RoofReconError(f"Points must be an (N, 3) array, got shape {xyz.shape}")
    n = len(xyz)
    cluster_id = np.asarray(cluster_id).reshape(-1).astype(np.int64)
    roof_shape = np.asarray(roof_shape).reshape(-1).astype(np.int64)
    for name, arr in (("cluster_id", cluster_id), ("roof_shape", roof_shape)):
        if len(arr) != n:
            raise RoofReconError(f"'{name}' has {len(arr)} values for {n} points")
    if rgb is not None:
        rgb = np.asarray(rgb, dtype=np.float64).reshape(-1, 3)
        if len(rgb) != n:
            raise RoofReconError(f"Colours have {len(rgb)} values for {n} points")
        rgb = np.nan_to_num(rgb)
    if normals is not None:
        normals = np.asarray(normals, dtype=np.float64).reshape(-1, 3)
        if len(normals) != n:
            raise RoofReconError(f"Normals have {len(normals)} values for {n} points")
    return xyz, cluster_id, roof_shape, rgb, normals
