"""Multi-cue RANSAC for roof planes (the paper's section 4.2), on one set of points.

A hypothesis a scores S = sum_i W(p_i, a) I(p_i, a) with W = W_dis * W_nv * W_rgb; plain RANSAC
is the same with W = 1. Hypotheses are scored in batches as one (points x hypotheses) matrix.
"""
from __future__ import annotations

import time
from typing import List, Optional, Tuple

import numpy as np
from scipy import ndimage
from scipy.spatial import cKDTree

from .parameters import COMPONENT_GRID_MAX_CELLS, RansacParameters

COLLINEAR_AREA_SHARE = 1e-3      # a minimal set spanning less area than this x its size squared is collinear
# Adaptive stop: the inlier share w decides the hypotheses needed; local sampling draws both
# neighbours from the smallest plane accepted at least this share of the time ...
MIN_LOCAL_SAMPLE_SUCCESS = 0.25
MAX_INLIER_SHARE = 0.999         # ... and w stays below 1 (log(1 - w) finite)

_CHUNK_ELEMENTS = 2_000_000  # points x hypotheses per matrix block: bounds memory on big roofs


def fit_plane_svd(xyz: np.ndarray) -> Tuple[np.ndarray, float]:
    """Least-squares plane (unit normal with z >= 0, offset d: n . p + d = 0) through the points."""
    centre = xyz.mean(axis=0)
    _, _, vt = np.linalg.svd(xyz - centre, full_matrices=False)
    normal = vt[-1]
    if normal[2] < 0:
        normal = -normal
    return normal, float(-normal @ centre)


def neighbour_table(xyz: np.ndarray, which: Optional[np.ndarray], k: int) -> np.ndarray:
    """(N, k) indices of the k nearest points (the point itself first) of the points `which`
    (default: all), -1 in the other rows: one query per point for all searches of a pyramid level
    (its normals and every minimal set), instead of one per hypothesis."""
    k = int(min(max(k, 3), len(xyz)))
    table = np.full((len(xyz), k), -1, np.int32)  # half the memory of intp on a stadium's million points
    rows = np.arange(len(xyz)) if which is None else np.flatnonzero(which)
    if len(rows) and len(xyz) >= 3:
        table[rows] = np.asarray(cKDTree(xyz).query(xyz[rows], k=k)[1]).reshape(len(rows), k)
    return table


def plane_hypotheses(xyz: np.ndarray, neighbours: np.ndarray, rng: np.random.Generator, count: int):
    """Planes through minimal sets: a random seed point and two of its nearest neighbours.

    Local minimal sets make most draws fall on one roof face, so few hypotheses are needed.
    neighbours: (M, k) each point's nearest points among xyz (-1: none, e.g. already fitted).
    Returns normals (H, 3), offsets (H,), the seed indices (H, 3) and a validity mask.
    """
    seeds = rng.integers(0, len(xyz), size=count)
    cand = neighbours[seeds]
    keys = rng.random(cand.shape)
    keys[(cand < 0) | (cand == seeds[:, None])] = 2.0  # never picked while a neighbour is left
    pick = np.argpartition(keys, 1, axis=1)[:, :2]  # the two smallest keys
    rows = np.arange(count)[:, None]
    sample = np.concatenate([seeds[:, None], cand[rows, pick]], axis=1)
    p = xyz[sample]
    normals = np.cross(p[:, 1] - p[:, 0], p[:, 2] - p[:, 0])
    norm = np.linalg.norm(normals, axis=1)
    scale = np.maximum(np.linalg.norm(p[:, 1:] - p[:, :1], axis=2).max(axis=1), 1e-9)
    valid = (norm > COLLINEAR_AREA_SHARE * scale ** 2) & (keys[rows, pick] < 2.0).all(axis=1)  # collinear: no plane
    normals = normals / np.maximum(norm, 1e-12)[:, None]
    normals *= np.where(normals[:, 2:3] < 0, -1.0, 1.0)
    d = -np.einsum("hi,hi->h", normals, p[:, 0])
    return normals, d, sample, valid


def multicue_weights(dist_m, cos_nv, colour_dist2, params: RansacParameters) -> np.ndarray:
    """W = W_dis * W_nv * W_rgb of points (rows) for hypotheses (columns), the paper's equations.

    dist_m: d(p, a); cos_nv: n(p) . n(a, p) (None: no normals); colour_dist2: ||c(p) - c(a)||^2
    (None: no colour). Normals are unit, so ||n(p) - n(a, p)||^2 = 2 - 2 |cos| with the model normal
    signed like the point's (a roof surface has no inside); a NaN normal or no colour gives weight 1.
    """
    return np.exp(-multicue_exponent(dist_m, cos_nv, colour_dist2, params))


def multicue_exponent(dist_m, cos_nv, colour_dist2, params: RansacParameters) -> np.ndarray:
    """-log W of multicue_weights: the sum of the three exponents (one exp for all of them)."""
    e = (dist_m * dist_m) / np.float32(params.sigma_dis_m ** 2)
    if cos_nv is not None:
        diff2 = np.where(np.isnan(cos_nv), 0.0, 2.0 - 2.0 * np.minimum(np.abs(cos_nv), 1.0))
        e = e + (diff2 / np.float32(params.sigma_nv ** 2)).astype(e.dtype)
    if colour_dist2 is not None:
        e = e + (np.maximum(colour_dist2, 0.0) / np.float32(params.sigma_rgb ** 2)).astype(e.dtype)
    return e


def normal_agrees(cos_nv, max_angle_deg: float):
    """Inlier test on normals: within max_angle_deg of the model (NaN normals pass)."""
    return np.isnan(cos_nv) | (np.abs(cos_nv) >= np.cos(np.radians(max_angle_deg)))


def point_terms(normals32, rgb32, params: RansacParameters, weighted: bool):
    """The per-point terms of score_hypotheses (normals with NaN zeroed, the normal exponent's constant
    per row, the colours' squared norms), computed once for all batches scored on the same points."""
    if not weighted:
        return None, None, None
    nv_const = point_c2 = None
    if normals32 is not None:  # a NaN normal adds nothing to the exponent: zeroed, with no constant term on its row
        missing = np.isnan(normals32).any(axis=1)
        normals32 = np.where(missing[:, None], np.float32(0.0), normals32)
        nv_const = np.where(missing, np.float32(0.0), np.float32(2.0 / params.sigma_nv ** 2))[:, None]
    if rgb32 is not None:
        point_c2 = np.sum(rgb32 * rgb32, axis=1)[:, None]
    return normals32, nv_const, point_c2


def score_hypotheses(xyz32, normals32, rgb32, hyp_normals, hyp_d, hyp_rgb, params: RansacParameters,
                     weighted: bool, threshold_m: float, terms=None):
    """Scores S (H,) and inlier counts (H,) of plane hypotheses, in blocks of points.

    W is taken as one exponential of the summed exponents of multicue_weights (one exp per matrix
    element instead of three), taken only where I(p, a) = 1. terms: point_terms(normals32, rgb32, ...)
    when already known.
    """
    hn = hyp_normals.astype(np.float32)
    hd = hyp_d.astype(np.float32)
    hc = None if (hyp_rgb is None or rgb32 is None or not weighted) else hyp_rgb.astype(np.float32)
    use_nv = weighted and normals32 is not None
    normals32, nv_const, point_c2 = point_terms(normals32, rgb32, params, weighted) if terms is None else terms
    nv_scale = np.float32(2.0 / params.sigma_nv ** 2)
    if hc is not None:
        rgb_scale = np.float32(1.0 / params.sigma_rgb ** 2)
        hyp_c2 = np.sum(hc * hc, axis=1)[None, :]
    dis_scale = np.float32(1.0 / params.sigma_dis_m ** 2)
    scores = np.zeros(len(hn))
    counts = np.zeros(len(hn))
    step = max(1, _CHUNK_ELEMENTS // max(len(hn), 1))
    for start in range(0, len(xyz32), step):
        sl = slice(start, start + step)
        dist = xyz32[sl] @ hn.T
        dist += hd
        np.abs(dist, out=dist)
        # W of the inliers only, summed per hypothesis in point order as the column sums of the
        # full matrix were (the same scores); the products stay whole-matrix BLAS calls
        flat = np.flatnonzero(~(dist >= threshold_m))  # (a NaN distance counted as before)
        row, col = np.divmod(flat, len(hn))
        counts += np.bincount(col, minlength=len(hn))
        if not weighted:
            continue
        expo = dist.ravel()[flat]
        expo *= expo
        expo *= dis_scale
        if use_nv:  # ||n(p) - n(a)||^2 / sigma^2 = (2 - 2 |cos|) / sigma^2 for unit normals
            cos = np.abs((normals32[sl] @ hn.T).ravel()[flat])
            np.minimum(cos, 1.0, out=cos)
            cos *= -nv_scale
            cos += nv_const[sl][row, 0]
            expo += cos
        if hc is not None:
            c2 = (rgb32[sl] @ hc.T).ravel()[flat]
            c2 *= -2.0
            c2 += point_c2[sl][row, 0]
            c2 += hyp_c2[0, col]
            np.maximum(c2, 0.0, out=c2)
            c2 *= rgb_scale
            expo += c2
        np.negative(expo, out=expo)
        np.exp(expo, out=expo)
        scores += np.bincount(col, expo.astype(np.float64), minlength=len(hn))
    return (scores if weighted else counts.copy()), counts


def slope_ok(nz, slope_range_deg) -> np.ndarray:
    """Whether planes with normal z-components nz have a slope within (min, max) degrees."""
    lo, hi = slope_range_deg
    return (nz >= np.cos(np.radians(hi)) - 1e-12) & (nz <= np.cos(np.radians(lo)) + 1e-12)


def like_rejected(hn, hd, rejected, threshold_m: float, max_angle_deg: float = 10.0) -> np.ndarray:
    """Hypotheses within max_angle_deg and the distance threshold (at the origin) of a rejected plane."""
    if not rejected:
        return np.zeros(len(hn), bool)
    rn = np.array([r[0] for r in rejected])
    rd = np.array([r[1] for r in rejected])
    parallel = np.abs(hn @ rn.T) > np.cos(np.radians(max_angle_deg))
    close = parallel & (np.abs(hd[:, None] - rd[None, :]) < threshold_m)
    return close.any(axis=1)


def best_plane_hypothesis(xyz, normals, rgb, rng: np.random.Generator, params: RansacParameters,
                          weighted: bool, threshold_m: float, deadline: float, slope_range_deg=(0.0, 90.0),
                          rejected=(), min_inliers: int = 0, neighbours: Optional[np.ndarray] = None):
    """The highest-scoring plane with a slope in range over batches of hypotheses, stopping
    adaptively (or None). Hypotheses like an already rejected plane are skipped, so that a failed
    candidate (a plane across the faces of a small roof) does not win again and again.

    The adaptive stop assumes a plane of at least min_inliers points: a smaller one would be
    rejected anyway, so a search that finds nothing ends once such a plane would have been hit.
    neighbours: neighbour_table rows of xyz (default: params.sample_neighbours of every point).
    """
    m = len(xyz)
    if neighbours is None:
        neighbours = neighbour_table(xyz, None, params.sample_neighbours)
    score_idx = np.arange(m)
    if m > params.score_sample_points:  # score on a fixed random subset: same ranking, bounded cost
        score_idx = np.sort(rng.choice(m, params.score_sample_points, replace=False))
    xyz32 = xyz[score_idx].astype(np.float32)
    n32 = None if (normals is None or not weighted) else normals[score_idx].astype(np.float32)
    c32 = None if (rgb is None or not weighted) else rgb[score_idx].astype(np.float32)
    terms = point_terms(n32, c32, params, weighted)
    best, best_score, best_count, drawn = None, -1.0, 0.0, 0
    needed = params.iterations
    while drawn < min(needed, params.iterations):
        count = int(min(params.batch_size, params.iterations - drawn))
        hn, hd, sample, valid = plane_hypotheses(xyz, neighbours, rng, count)
        valid &= slope_ok(hn[:, 2], slope_range_deg) & ~like_rejected(hn, hd, rejected, threshold_m)
        drawn += count
        if valid.any():
            hn, hd, sample = hn[valid], hd[valid], sample[valid]
            hc = None if c32 is None else rgb[sample].mean(axis=1)  # c(a): mean colour of the seeds
            s, c = score_hypotheses(xyz32, n32, c32, hn, hd, hc, params, weighted, threshold_m, terms)
            j = int(np.argmax(s))
            if s[j] > best_score:
                best, best_score, best_count = (hn[j], float(hd[j])), float(s[j]), float(c[j])
        # local sampling succeeds when the seed lands on the plane and its neighbours follow
        w = min(max((best_count / len(score_idx)) ** 2, MIN_LOCAL_SAMPLE_SUCCESS * min_inliers / m, 1e-12),
                MAX_INLIER_SHARE)
        needed = int(np.ceil(np.log(1.0 - params.confidence) / np.log(1.0 - w)))
        if time.monotonic() > deadline:
            break
    return best


def fit_plane_weighted(xyz: np.ndarray, w: np.ndarray) -> Tuple[np.ndarray, float]:
    """Weighted least-squares plane (unit normal with z >= 0, offset d) through the points."""
    w = w / max(float(w.sum()), 1e-12)
    centre = w @ xyz
    q = xyz - centre
    _, vec = np.linalg.eigh((q * w[:, None]).T @ q)
    normal = vec[:, 0] * (1.0 if vec[2, 0] >= 0 else -1.0)
    return normal, float(-normal @ centre)


def refine_plane(xyz, normals, plane, params: RansacParameters, weighted: bool, threshold_m: float,
                 max_angle_deg: Optional[float], slope_range_deg=(0.0, 90.0), rounds: int = 2):
    """Local optimisation: refit on the inliers, weighted by W, kept only while the score S rises
    and the slope stays in range.

    An unweighted refit on a small noisy roof drifts towards the plane cutting across its faces
    (their ridge band holds more points), or tilts a small flat roof whose edges sag; weighting by W,
    requiring a better score and keeping the slope range prevent that.
    """
    x32 = xyz.astype(np.float32)
    n32 = None if normals is None else normals.astype(np.float32)
    best = plane
    terms = point_terms(n32, None, params, weighted)
    best_s = score_hypotheses(x32, n32, None, plane[0][None], np.array([plane[1]]), None, params,
                              weighted, threshold_m, terms)[0][0]
    for _ in range(rounds):
        inl = plane_inliers(xyz, normals, best, threshold_m, max_angle_deg)
        if inl.sum() < 3:
            break
        dist = np.abs(xyz[inl] @ best[0] + best[1])
        cos = None if normals is None else normals[inl] @ best[0]
        w = multicue_weights(dist, cos, None, params) if weighted else np.ones(int(inl.sum()))
        cand = fit_plane_weighted(xyz[inl], w)
        s = score_hypotheses(x32, n32, None, cand[0][None], np.array([cand[1]]), None, params,
                             weighted, threshold_m, terms)[0][0]
        if s <= best_s or not slope_ok(cand[0][2], slope_range_deg):
            break
        best, best_s = cand, s
    return best


def normal_spread_deg(normals, normal) -> float:
    """Median angle between point normals and a plane's normal (NaN normals ignored)."""
    cos = np.abs(normals @ normal)
    cos = cos[np.isfinite(cos)]
    return float(np.degrees(np.arccos(np.clip(np.median(cos), -1.0, 1.0)))) if len(cos) else 0.0


def member_normal_angle_deg(normal, params: RansacParameters) -> float:
    """Normal test of a new plane's members: a sloped plane's neighbours on a hip or gable differ by
    only 28-41 deg (slopes 20-30 deg), so its members must agree more closely than a flat plane's."""
    flat = normal[2] >= np.cos(np.radians(params.flat_max_slope_deg))
    limit = params.max_normal_angle_deg
    return limit if flat else min(limit, params.sloped_member_angle_deg)


def plane_inliers(xyz, normals, plane, threshold_m: float, max_angle_deg: Optional[float]):
    """Mask of points within the distance threshold (and normal angle, when given) of a plane."""
    normal, d = plane
    ok = np.abs(xyz @ normal + d) < threshold_m
    if max_angle_deg is not None and normals is not None:
        ok &= normal_agrees(normals @ normal, max_angle_deg)
    return ok


def plan_extent(xy: np.ndarray) -> Tuple[float, float]:
    """Width and length of a point set in plan (across and along its main direction, as if uniformly filled)."""
    if len(xy) < 3:
        return 0.0, 0.0
    ev = np.maximum(np.linalg.eigvalsh(np.cov(xy.T)), 0.0)
    return float(np.sqrt(12.0 * ev[0])), float(np.sqrt(12.0 * ev[1]))


def plausible_plan_shape(xy: np.ndarray, min_width_m: float, max_elongation: float = 3.0) -> bool:
    """A roof face is not a long strip narrower than min_width_m (a rounded ridge or a smeared edge);
    a compact small face (the triangle of a small hip, a 2 m gable face) is kept."""
    width, length = plan_extent(xy)
    return width >= min_width_m or (width > 0.0 and length <= max_elongation * width)


def connected_parts(xy: np.ndarray, gap_m: float, bridge_xy: Optional[np.ndarray] = None) -> np.ndarray:
    """Component label per point: points in 8-adjacent cells of size gap_m are connected, also
    through bridge points (a dome or vault standing on the roof does not cut it in two)."""
    if len(xy) == 0:
        return np.zeros(0, np.int64)
    if bridge_xy is not None and len(bridge_xy):
        return connected_parts(np.concatenate([xy, bridge_xy]), gap_m)[:len(xy)]
    lo = xy.min(axis=0)
    extent = float(np.max(xy.max(axis=0) - lo))
    gap = max(gap_m, extent / COMPONENT_GRID_MAX_CELLS, 1e-6)  # keep the grid bounded on huge roofs
    ij = np.floor((xy - lo) / gap).astype(np.int64)
    grid = np.zeros(ij.max(axis=0) + 1, bool)
    grid[ij[:, 0], ij[:, 1]] = True
    lab, _ = ndimage.label(grid, structure=np.ones((3, 3), bool))
    return lab[ij[:, 0], ij[:, 1]] - 1


def extract_planes(xyz, normals, rgb, active, params: RansacParameters, rng: np.random.Generator,
                   weighted: bool, min_points: int, max_mse_m2: float, segmented_ratio: float,
                   gap_m: float, deadline: float, max_planes: int, slope_range_deg=(0.0, 90.0),
                   bridge_xy: Optional[np.ndarray] = None, max_failures: int = 3,
                   neighbours: Optional[np.ndarray] = None) -> List[Tuple[np.ndarray, float, np.ndarray]]:
    """Iterative RANSAC on the active points: find the best plane, keep its connected inliers, repeat.

    Stops when the segmented ratio (of all points given, fitted before or now) is reached, when the
    best plane has fewer than min_points connected inliers, or its MSE exceeds max_mse_m2, or after
    max_failures candidates in a row were rejected. Hypotheses
    have a slope within slope_range_deg (the roof shape label tells flat from sloped roofs); a refitted
    plane may leave the range but never exceed its maximum.
    Returns (normal, d, indices) per plane; a plane spanning separate roofs becomes one per part.
    neighbours: neighbour_table of xyz with rows for the active points (default: computed here);
    minimal sets are drawn among each seed's neighbours still unfitted.
    """
    thr = params.distance_threshold_m
    remaining = np.flatnonzero(active)
    if neighbours is None:
        neighbours = neighbour_table(xyz, active, params.sample_neighbours)
    neighbours = neighbours[:, :max(params.sample_neighbours, 3)]
    position = np.full(len(xyz) + 1, -1, np.int32)  # of each point among the remaining ones; the last: none
    fitted = len(xyz) - len(remaining)
    planes: List[Tuple[np.ndarray, float, np.ndarray]] = []
    rejected: List[Tuple[np.ndarray, float]] = []
    failures = 0
    while (len(remaining) >= max(min_points, 3) and fitted < segmented_ratio * len(xyz)
           and len(planes) < max_planes and failures < max_failures and time.monotonic() < deadline):
        pts = xyz[remaining]
        nrm = None if normals is None else normals[remaining]
        position[remaining] = np.arange(len(remaining))
        plane = best_plane_hypothesis(pts, nrm, None if rgb is None else rgb[remaining], rng, params,
                                      weighted, thr, deadline, slope_range_deg, rejected, min_points,
                                      position[neighbours[remaining]])
        position[remaining] = -1
        if plane is None:
            failures += 1
            continue
        rejected.append(plane)  # until accepted below
        angle = member_normal_angle_deg(plane[0], params) if weighted else None
        plane = refine_plane(pts, nrm if weighted else None, plane, params, weighted, thr, angle, slope_range_deg)
        rejected.append(plane)
        inl = np.flatnonzero(plane_inliers(pts, nrm, plane, thr, angle))
        parts = connected_parts(pts[inl, :2], gap_m, bridge_xy)
        sizes = np.bincount(parts) if len(parts) else np.zeros(0, int)
        keep = [k for k in np.flatnonzero(sizes >= min_points)
                if plausible_plan_shape(pts[inl[parts == k], :2], params.min_width_m)]
        if len(keep) == 0:
            failures += 1
            continue
        biggest = inl[parts == keep[int(np.argmax(sizes[keep]))]]
        n, d = fit_plane_svd(pts[biggest])
        # the refit may be up to twice as steep as the hypotheses (a small flat roof whose eaves the
        # smoothing dragged down refits 7-10 deg steep), never steeper than a roof
        if not slope_ok(n[2], (0.0, min(2.0 * slope_range_deg[1], params.max_slope_deg))):
            failures += 1  # a wall or smeared edge, not a roof (the lower bound only guides hypotheses)
            continue
        if np.mean((pts[biggest] @ n + d) ** 2) > max_mse_m2:
            break
        if weighted and nrm is not None and normal_spread_deg(nrm[biggest], n) > params.max_normal_spread_deg:
            failures += 1  # its points' normals disagree: a plane cutting across faces or slabs
            continue
        taken = []
        for part in keep:
            members = inl[parts == part]
            n, d = fit_plane_svd(pts[members])
            planes.append((n, d, remaining[members]))
            taken.append(members)
        taken = np.concatenate(taken)
        fitted += len(taken)
        remaining = np.delete(remaining, taken)
        failures = 0
        del rejected[-2:]
    return planes

