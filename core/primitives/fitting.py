"""Stage 6: fit roof primitives per building, choosing the fitter by the points' roof shape.

Points labelled flat/sloped go to multi-cue hierarchical RANSAC (or a baseline); cylindrical and
spherical points go to curved RANSAC first and whatever it rejects joins the planar path.
"""
from __future__ import annotations

import time
from dataclasses import replace
from typing import Dict, List, Optional, Tuple

import numpy as np

from .curved_ransac import curved_min_points, curved_ransac
from ..errors import RoofReconError
from .hierarchical_ransac import PlaneSegmentation, hierarchical_ransac
from .multicue_ransac import fit_plane_svd
from .noise_level import roof_noise_m
from ..neighbourhood import estimate_normals
from .types import CYLINDER, PLANE, SPHERE, RoofPrimitive, plane_slope_azimuth
from ..progress import NO_PROGRESS, Progress
from .parameters import RansacParameters
from .region_growing import LOOSE, STRICT, region_growing

__all__ = ["METHODS", "RansacParameters", "fit_roof_primitives"]

# hierarchical: the paper's method; multicue: the same on level 0 only; plain: W = 1, level 0 only;
# region_growing (loose thresholds) and region_growing_strict: the PCL-style baseline.
METHODS = ("hierarchical", "multicue", "plain", "region_growing", "region_growing_strict")
FLAT, SLOPED, CYLINDRICAL, SPHERICAL, SHAPE_NONE = 0, 1, 2, 3, 255
# Curved against planar (issue 20): BIC on residuals capped at ROBUST_CAP_SIGMAS of the building's
# roof noise, with the classifier's belief in its curved label as the prior.
CURVED_PRIOR = 0.7          # probability of a curved label being right, when no probability is given
ROBUST_CAP_SIGMAS = 3.0     # a residual beyond this costs as an outlier does, whichever model
MIN_ROOF_NOISE_M = 0.03     # the noise used is at least this: a lidar-clean roof is not noise-free
CURVED_PARAMETERS = {CYLINDER: 5, SPHERE: 4}   # axis line and radius; centre and radius
PLANE_PARAMETERS = 3
GABLE_MIN_SIDE_POINTS = 10  # a side of the gable alternative with fewer points has no plane
JUDGE_REACH_M = 1.0         # points the curved fit rejected this close to its inliers are judged too
MAX_ALTERNATIVE_PLANES = 4  # a planar roof a curved fit can be mistaken for: shed, gable, hip; more
                            # planes on one curved primitive's points are the facets of a vault or dome


def fit_roof_primitives(xyz: np.ndarray, cluster_id: np.ndarray, roof_shape: np.ndarray,
                        rgb: Optional[np.ndarray] = None, normals: Optional[np.ndarray] = None,
                        params: RansacParameters = RansacParameters(), seed: int = 0,
                        method: str = "hierarchical", progress: Progress = NO_PROGRESS,
                        building_keys: Optional[Dict[int, int]] = None,
                        shape_probability: Optional[np.ndarray] = None) -> Tuple[np.ndarray, List[RoofPrimitive]]:
    """primitive_id per point (int32, -1 = none) and the primitives of all buildings.

    building_id = cluster_id; primitive ids are unique over the scene. Each building is seeded
    from (seed, its key), so results do not depend on which other buildings are present; the key is
    the building id unless `building_keys` gives one that does not depend on how clusters were
    numbered either (tiles number the same building differently).
    shape_probability: the classifier's probability of each point's roof shape, the prior of the
    curved-or-planar choice (None: CURVED_PRIOR).
    """
    xyz, cluster_id, roof_shape, rgb, normals = _checked(xyz, cluster_id, roof_shape, rgb, normals, method)
    if shape_probability is not None:
        shape_probability = np.asarray(shape_probability, np.float64).reshape(-1)
        if len(shape_probability) != len(xyz):
            raise RoofReconError(f"Shape probabilities have {len(shape_probability)} values for {len(xyz)} points")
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
                             None if shape_probability is None else shape_probability[idx])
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
                 shape_probability: Optional[np.ndarray] = None):
    """[(point indices, RoofPrimitive)] of one building (ids filled in by the caller).

    As the paper, each roof shape is fitted on its own points: curved first, then flat points with
    near-horizontal planes and sloped points with tilted ones (with the flat points too when the flat
    pass could not explain most of them); last, what the curved fit rejected, with planes of any slope.
    A curved primitive becomes the planes RANSAC finds on its points when they explain them better
    (curved_or_planes: BIC at the building's roof noise, the classifier's label as the prior).
    """
    centre = xyz.mean(axis=0)
    local = xyz - centre  # float32 scoring stays precise at UTM offsets
    found = []
    replaced = []  # planes of the points a curved fit claimed but planes explain better
    free = np.zeros(len(xyz), bool)  # points rejected by an earlier fit
    curved_normals = normals
    if curved_normals is None and np.any((roof_shape == CYLINDRICAL) | (roof_shape == SPHERICAL)):
        curved_normals = estimate_normals(local, params.normal_neighbours)
    noise_m = None  # the building's roof noise, measured once it is needed
    for shape, kind in ((CYLINDRICAL, CYLINDER), (SPHERICAL, SPHERE)):
        idx = np.flatnonzero(roof_shape == shape)
        if len(idx) < params.min_points:
            free[idx] = True
            continue
        labels, fitted = curved_ransac(local[idx], curved_normals[idx], kind, params, seed + shape,
                                       weighted=method != "plain")
        free[idx[labels < 0]] = True  # rejected by the curved fit: back to the planar path
        rejected = idx[labels < 0]
        for k, p in enumerate(fitted):
            members = idx[labels == k]
            # judged on its inliers and the rejected points among them: the inliers alone were
            # chosen by the curved model, which would favour it
            region = np.concatenate([members, rejected[_near_in_plan(local[rejected], local[members],
                                                                     JUDGE_REACH_M)]])
            curved = _curved_primitive(kind, shape, dict(p), np.zeros(3), len(members))
            alternatives = {"planes": segment_planes(local[region], None, None, params, seed + shape + k,
                                                     method, (0.0, params.max_slope_deg))}
            if noise_m is None:
                noise_m = max(roof_noise_m(local, np.zeros(len(local), np.int64), seed), MIN_ROOF_NOISE_M)
            if kind == CYLINDER:
                alternatives["gable"] = gable_along_axis(local[region], curved, noise_m)
            prior = CURVED_PRIOR if shape_probability is None else float(np.mean(shape_probability[members]))
            choice = curved_or_planes(local[region], curved, alternatives, noise_m, prior)
            seg = alternatives.get(choice["choice"])
            if seg is None:
                prim = _curved_primitive(kind, shape, p, centre, len(members))
                prim.extra["curved_vs_planar"] = choice
                found.append((members, prim))
                continue
            free[region[seg.labels < 0]] = True
            free[region[seg.labels >= 0]] = False
            for j in range(len(seg.normals)):
                part = region[seg.labels == j]
                prim = _plane_primitive(seg, j, local[part], centre, planar_shape(seg.normals[j], params))
                prim.extra["curved_vs_planar"] = choice
                replaced.append((part, prim))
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
            found = [(m, p) for m, p in found if not (p.kind == PLANE and p.roof_shape == FLAT)]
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
            kind = shape if shape is not None else planar_shape(seg.normals[k], params)
            found.append((members, _plane_primitive(seg, k, local[members], centre, kind)))
    return found + replaced


def planar_shape(normal, params: RansacParameters) -> int:
    """FLAT or SLOPED by a plane's slope."""
    return FLAT if plane_slope_azimuth(normal)[0] < params.flat_max_slope_deg else SLOPED


def _near_in_plan(xyz: np.ndarray, reference: np.ndarray, reach_m: float) -> np.ndarray:
    """Boolean per point: within reach_m in plan of a reference point."""
    if len(xyz) == 0 or len(reference) == 0:
        return np.zeros(len(xyz), bool)
    from scipy.spatial import cKDTree

    distance, _ = cKDTree(reference[:, :2]).query(xyz[:, :2], distance_upper_bound=reach_m)
    return np.isfinite(distance)


def gable_along_axis(xyz: np.ndarray, cylinder: RoofPrimitive, noise_m: float) -> PlaneSegmentation:
    """The gable alternative to a barrel vault: one plane each side of the cylinder's axis in plan
    (least squares, refitted once without the points beyond ROBUST_CAP_SIGMAS x noise_m); no plane
    where a side has fewer than GABLE_MIN_SIDE_POINTS."""
    a = np.asarray(cylinder.params["axis_dir"], np.float64)
    q = np.asarray(cylinder.params["axis_point"], np.float64)
    ah = a[:2] / max(np.linalg.norm(a[:2]), 1e-12)
    side = ((xyz[:, 0] - q[0]) * ah[1] - (xyz[:, 1] - q[1]) * ah[0] > 0).astype(np.int64)
    labels = np.full(len(xyz), -1, np.int64)
    normals, offsets = [], []
    for s in (0, 1):  # the two sides of the ridge
        part = np.flatnonzero(side == s)
        if len(part) < GABLE_MIN_SIDE_POINTS:
            continue
        normal, d = fit_plane_svd(xyz[part])
        near = part[np.abs(xyz[part] @ normal + d) <= ROBUST_CAP_SIGMAS * noise_m]
        if len(near) >= GABLE_MIN_SIDE_POINTS:
            normal, d = fit_plane_svd(xyz[near])
        labels[part] = len(normals)
        normals.append(normal)
        offsets.append(d)
    return PlaneSegmentation(labels, np.array(normals).reshape(-1, 3), np.array(offsets),
                             np.zeros(len(normals), np.int64))


def curved_or_planes(xyz: np.ndarray, curved: RoofPrimitive, alternatives: dict, noise_m: float,
                     prior_curved: float) -> dict:
    """Which explains a curved primitive's points best, the curved surface or one of the planar
    alternatives ({name: PlaneSegmentation}: the planes RANSAC finds, a gable along a vault's axis;
    one of more than MAX_ALTERNATIVE_PLANES planes is no alternative): the lowest BIC, with residuals capped at ROBUST_CAP_SIGMAS x noise_m (an outlier costs the same
    under any model), PLANE_PARAMETERS per plane, and -2 ln(prior) for the prior of each side.
    Returns the choice (the curved kind or the alternative's name), bic_curved, bic_planar (the best
    alternative's) and bic_<name> of each alternative, as recorded on the primitives.

    Correlated noise makes neighbouring residuals alike, so the points weigh as fewer independent
    ones (AR(1): n (1 - rho) / (1 + rho), rho the correlation of the best model's residuals with
    their nearest neighbour's): on a clean cloud a gable's planes are within the noise while no
    cylinder is and the evidence decides; under smooth, correlated noise a cylinder and a gable fit
    a rounded ridge about as well, and the prior does.
    """
    from scipy.spatial import cKDTree

    residuals = {curved.kind: _signed_curved_distance(xyz, curved)}
    n_planes = {}
    for name, seg in alternatives.items():
        if 0 < len(seg.normals) <= MAX_ALTERNATIVE_PLANES:
            signed = xyz @ np.asarray(seg.normals).T + np.asarray(seg.offsets)   # (points, planes)
            own = np.where(seg.labels >= 0, seg.labels, np.argmin(np.abs(signed), axis=1))
            residuals[name] = signed[np.arange(len(xyz)), own]
            n_planes[name] = len(seg.normals)
    capped = {k: np.minimum((r / noise_m) ** 2, ROBUST_CAP_SIGMAS ** 2) for k, r in residuals.items()}
    best_fit = min(capped, key=lambda k: capped[k].sum())
    r = np.clip(residuals[best_fit], -ROBUST_CAP_SIGMAS * noise_m, ROBUST_CAP_SIGMAS * noise_m)
    _, nearest = cKDTree(xyz[:, :2]).query(xyz[:, :2], k=min(2, len(xyz)))
    rho = np.corrcoef(r, r[nearest[:, -1]])[0, 1] if len(xyz) > 2 else 0.0
    rho = float(np.clip(np.nan_to_num(rho), 0.0, 0.99))
    n_eff = max(len(xyz) * (1.0 - rho) / (1.0 + rho), 2.0)

    def bic(name, n_parameters, prior):
        return float(n_eff / len(xyz) * capped[name].sum() + n_parameters * np.log(n_eff) - 2.0 * np.log(prior))

    prior_curved = float(np.clip(prior_curved, 1e-3, 1.0 - 1e-3))
    record = {"choice": curved.kind, "bic_curved": bic(curved.kind, CURVED_PARAMETERS[curved.kind], prior_curved),
              "bic_planar": float("inf"), "n_planes": 0, "noise_m": float(noise_m),
              "prior_curved": prior_curved, "independent_points": n_eff}
    for name in alternatives:
        score = bic(name, PLANE_PARAMETERS * n_planes[name], 1.0 - prior_curved) if name in n_planes else float("inf")
        record[f"bic_{name}"] = score
        if score < record["bic_planar"]:
            record["bic_planar"], record["n_planes"] = score, n_planes[name]
            if score < record["bic_curved"]:
                record["choice"] = name
    record["residual_correlation"] = rho
    return record


def _signed_curved_distance(xyz: np.ndarray, curved: RoofPrimitive) -> np.ndarray:
    """Signed distance to a cylinder or sphere (positive outside): the sign tells a rounded ridge's
    systematic misfit from noise."""
    p = curved.params
    if curved.kind == SPHERE:
        return np.linalg.norm(xyz - np.asarray(p["center"]), axis=1) - float(p["radius"])
    a = np.asarray(p["axis_dir"], np.float64)
    v = xyz - np.asarray(p["axis_point"], np.float64)
    return np.linalg.norm(v - np.outer(v @ a, a), axis=1) - float(p["radius"])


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


def _curved_primitive(kind, shape, p, centre, n_inliers) -> RoofPrimitive:
    rmse = float(p.pop("rmse_m"))
    if kind == CYLINDER:
        p["axis_point"] = p["axis_point"] + centre
        slope = float(np.degrees(np.arcsin(min(abs(p["axis_dir"][2]), 1.0))))  # of the axis
        azimuth = float(np.degrees(np.arctan2(p["axis_dir"][0], p["axis_dir"][1])) % 180.0)
    else:
        p["center"] = p["center"] + centre
        slope, azimuth = 0.0, 0.0
    return RoofPrimitive(-1, -1, kind, shape, p, n_inliers, rmse, 0, slope, azimuth)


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
