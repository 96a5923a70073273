"""Iterative RANSAC for curved roofs: cylinders (barrel vaults) and spheres (domes).

The paper fits curved roofs with conventional iterative RANSAC (W = 1). Hypotheses are drawn in
batches from minimal sets and scored as one (points x hypotheses) matrix; the best is refitted by
geometric least squares on its inliers. Points no curved primitive takes go back to the planar path.
"""
from __future__ import annotations

import time
from typing import Dict, List, Tuple

import numpy as np
from scipy.optimize import least_squares
from scipy.spatial import cKDTree

from .multicue_ransac import connected_parts, multicue_exponent, normal_agrees
from .parameters import RansacParameters

_CHUNK_ELEMENTS = 2_000_000
_REFIT_POINTS = 3000
SAMPLE_NEIGHBOURS = 48           # minimal sets come from a seed's k nearest, k at least this ...
SAMPLE_NEIGHBOURS_SHARE = 10     # ... or a tenth of the points
LOCAL_AXIS_SHARE = 0.3           # cylinder hypotheses whose axis comes from the seed's neighbours' normals ...
LOCAL_AXIS_NEIGHBOURS = 64       # ... of this many neighbours
ROBUST_LOSS_SCALE_M = 0.3        # refits: residuals beyond this weigh less (soft L1)
CURVED_PARAMETERS = 5            # a cylinder's: fewer points fit no curved primitive
LEFTOVER_JOIN_THRESHOLDS = 1.5   # leftovers closer than this x distance_threshold_m join a fitted roof
ARC_KEPT_PERCENT = 95.0          # the arc a primitive's points span leaves out the outer 5 %
FORWARD_STEP = np.finfo(float).eps ** 0.5  # relative step of the refits' Jacobian (least_squares' own)


def _unit(v):
    return v / np.maximum(np.linalg.norm(v, axis=-1, keepdims=True), 1e-12)


def _local_samples(xyz, tree, rng, count: int, size: int):
    """Minimal sets of `size` points: a random seed and neighbours from a wide neighbourhood."""
    m = len(xyz)
    k = int(min(m, max(SAMPLE_NEIGHBOURS, m // SAMPLE_NEIGHBOURS_SHARE)))
    seeds = rng.integers(0, m, size=count)
    _, nb = tree.query(xyz[seeds], k=k)
    nb = np.asarray(nb).reshape(count, k)
    pick = _smallest_keys(rng.random((count, k - 1)), size - 1) + 1
    return np.concatenate([seeds[:, None], nb[np.arange(count)[:, None], pick]], axis=1), nb


def _smallest_keys(keys: np.ndarray, n: int) -> np.ndarray:
    """np.argsort(keys, axis=1)[:, :n], without sorting whole rows: the n + 1 smallest keys of each
    row are partitioned out and sorted. Where two of them are equal the order argsort gives is its
    own, so such rows (about never, for random floats) are sorted whole as before."""
    if keys.shape[1] <= n + 1:
        return np.argsort(keys, axis=1)[:, :n]
    rows = np.arange(len(keys))[:, None]
    least = np.argpartition(keys, n, axis=1)[:, :n + 1]
    least = least[rows, np.argsort(keys[rows, least], axis=1)]
    ranked = keys[rows, least]
    out = least[:, :n]
    tied = np.flatnonzero(np.any(ranked[:, 1:] <= ranked[:, :-1], axis=1))
    if len(tied):
        out[tied] = np.argsort(keys[tied], axis=1)[:, :n]
    return out


def _smallest_direction(normals):
    """Direction most orthogonal to a set of normals (the axis of a cylinder's Gaussian image)."""
    ok = np.isfinite(normals).all(axis=-1)
    n = np.where(ok[..., None], normals, 0.0)
    _, vec = np.linalg.eigh(np.einsum("...ki,...kj->...ij", n, n))
    return vec[..., :, 0]


def global_axes(xyz, normals) -> np.ndarray:
    """Candidate axes of a cylinder over all its points: the plan's principal axes and, with normals,
    the direction most orthogonal to them (the same for every batch of one search)."""
    centred = xyz[:, :2] - xyz[:, :2].mean(axis=0)
    _, plan_axes = np.linalg.eigh(centred.T @ centred)
    candidates = [np.r_[plan_axes[:, 1], 0.0], np.r_[plan_axes[:, 0], 0.0]]
    if normals is not None:
        candidates.append(_smallest_direction(normals))
    return np.array(candidates)


def cylinder_hypotheses(xyz, normals, tree, rng, count, params: RansacParameters, candidates=None):
    """Axis from the normals (global or around the seed) or the plan's principal axes; circle through 3 points.
    candidates: global_axes(xyz, normals), when known."""
    sample, nb = _local_samples(xyz, tree, rng, count, 3)
    candidates = global_axes(xyz, normals) if candidates is None else candidates
    axes = candidates[rng.integers(0, len(candidates), size=count)]
    if normals is not None:
        local = _smallest_direction(normals[nb[:, :LOCAL_AXIS_NEIGHBOURS]])
        use_local = rng.random(count) < LOCAL_AXIS_SHARE
        axes[use_local] = local[use_local]
    axes = _unit(axes)
    # orthonormal frame (e1, e2) across each axis, circumcircle of the 3 projected points
    helper = np.where(np.abs(axes[:, 2:3]) < 0.9, [[0.0, 0.0, 1.0]], [[1.0, 0.0, 0.0]])
    e1 = _unit(np.cross(axes, helper))
    e2 = np.cross(axes, e1)
    p = xyz[sample]
    u = np.einsum("hki,hi->hk", p, e1)
    v = np.einsum("hki,hi->hk", p, e2)
    (ax, bx, cx), (ay, by, cy) = u.T, v.T
    den = 2.0 * (ax * (by - cy) + bx * (cy - ay) + cx * (ay - by))
    a2, b2, c2 = ax * ax + ay * ay, bx * bx + by * by, cx * cx + cy * cy
    safe = np.where(np.abs(den) > 1e-9, den, 1.0)
    uc = (a2 * (by - cy) + b2 * (cy - ay) + c2 * (ay - by)) / safe
    vc = (a2 * (cx - bx) + b2 * (ax - cx) + c2 * (bx - ax)) / safe
    radius = np.hypot(ax - uc, ay - vc)
    valid = (np.abs(den) > 1e-9) & (radius >= params.min_radius_m) & (radius <= params.max_radius_m)
    return axes, uc[:, None] * e1 + vc[:, None] * e2, radius, valid


def sphere_hypotheses(xyz, tree, rng, count, params: RansacParameters):
    """Spheres through 4 points: 2 c . p + k = |p|^2 solved per minimal set."""
    sample, _ = _local_samples(xyz, tree, rng, count, 4)
    p = xyz[sample]
    a = np.concatenate([2.0 * p, np.ones((count, 4, 1))], axis=2)
    b = np.sum(p * p, axis=2)
    scale = np.maximum(np.abs(p - p[:, :1]).max(axis=(1, 2)), 1e-9)
    ok = np.abs(np.linalg.det(a)) > 1e-6 * scale ** 3
    sol = np.zeros((count, 4))
    if ok.any():
        sol[ok] = np.linalg.solve(a[ok], b[ok][..., None])[..., 0]
    centre = sol[:, :3]
    r2 = sol[:, 3] + np.sum(centre * centre, axis=1)
    radius = np.sqrt(np.maximum(r2, 0.0))
    valid = ok & (r2 > 0) & (radius >= params.min_radius_m) & (radius <= params.max_radius_m)
    return centre, radius, valid


def cylinder_distance(xyz, axes, points, radius, normals=None):
    """|distance to axis - radius| of points (rows) for cylinders (columns), and the cosine between
    each point's normal and the cylinder's normal at it (None without normals)."""
    # |p - q|^2 - ((p - q) . a)^2, evaluated in place on (points x cylinders) blocks: the same
    # operations in the same order as the plain expression, without its temporaries
    along = xyz @ axes.T
    along -= np.einsum("hi,hi->h", points, axes)
    rad = 2.0 * xyz @ points.T
    np.subtract(np.sum(xyz * xyz, axis=1)[:, None], rad, out=rad)
    rad += np.sum(points * points, axis=1)[None, :]
    rad -= along * along
    np.maximum(rad, 0.0, out=rad)
    np.sqrt(rad, out=rad)
    cos = None
    if normals is not None:  # n(p) . (v - (v . a) a) / |...| with v = p - q
        cos = normals @ points.T
        np.subtract(np.sum(normals * xyz, axis=1)[:, None], cos, out=cos)
        along *= normals @ axes.T
        cos -= along
        cos /= np.maximum(rad, 1e-9)
    rad -= radius
    return np.abs(rad, out=rad), cos


def sphere_distance(xyz, centres, radius, normals=None):
    d2 = (np.sum(xyz * xyz, axis=1)[:, None] - 2.0 * xyz @ centres.T
          + np.sum(centres * centres, axis=1)[None, :])
    dist = np.sqrt(np.maximum(d2, 0.0))
    cos = None
    if normals is not None:
        cos = (np.sum(normals * xyz, axis=1)[:, None] - normals @ centres.T) / np.maximum(dist, 1e-9)
    return np.abs(dist - radius), cos


def _scores(xyz, normals, distance, params: RansacParameters, weighted: bool, n_hyp: int):
    """S = sum I W per hypothesis: W = W_dis * W_nv when weighted (multi-cue), else 1."""
    scores = np.zeros(n_hyp)
    step = max(1, _CHUNK_ELEMENTS // max(n_hyp, 1))
    for start in range(0, len(xyz), step):
        sl = slice(start, start + step)
        dist, cos = distance(xyz[sl], None if (normals is None or not weighted) else normals[sl])
        inlier = dist < params.distance_threshold_m
        if weighted:
            if cos is not None:
                inlier &= normal_agrees(cos, params.max_normal_angle_deg)
            # W of the inliers only (about a quarter of the matrix; I(p, a) = 0 elsewhere), summed per
            # hypothesis in point order as the column sums of the full matrix were: the same scores
            flat = np.flatnonzero(inlier)
            expo = multicue_exponent(dist.ravel()[flat], None if cos is None else cos.ravel()[flat], None, params)
            np.negative(expo, out=expo)
            scores += np.bincount(flat % n_hyp, np.exp(expo, out=expo), minlength=n_hyp)
        else:
            scores += inlier.sum(axis=0)
    return scores


def forward_difference_jacobian(residuals, x: np.ndarray, f: np.ndarray) -> np.ndarray:
    """(m, n) Jacobian of residuals at x by forward differences, exactly as least_squares' default
    '2-point' scheme (same steps, same arithmetic), from one call of `residuals` on the n stepped
    parameter vectors ((n, n) -> (n, m)) instead of n calls: the refit's cost was Python, not points.
    f: the residuals at x."""
    sign = (x >= 0).astype(float) * 2 - 1
    h = FORWARD_STEP * sign * np.maximum(1.0, np.abs(x))
    stepped = x + np.diag(h)
    dx = np.diag(stepped) - x  # the step as represented
    return ((residuals(stepped) - f) / dx[:, None]).T


def least_squares_refit(residuals, x0: np.ndarray) -> np.ndarray:
    """Robust (soft L1) least squares of batched residuals ((P, n) parameter vectors -> (P, m));
    the same solution as least_squares with its default Jacobian, evaluated in batches."""
    last = {}

    def fun(x):
        last["x"], last["f"] = x.copy(), residuals(x[None])[0]
        return last["f"]

    def jac(x):  # least_squares asks for it right after the residuals at the same x
        f = last["f"] if "x" in last and np.array_equal(last["x"], x) else residuals(x[None])[0]
        return forward_difference_jacobian(residuals, x, f)

    return least_squares(fun, x0, jac=jac, loss="soft_l1", f_scale=ROBUST_LOSS_SCALE_M).x


def refit_cylinder(xyz, axis, point, radius):
    """Geometric least squares: axis angles, axis position across the axis, radius."""
    helper = np.array([0.0, 0.0, 1.0]) if abs(axis[2]) < 0.9 else np.array([1.0, 0.0, 0.0])
    e1 = _unit(np.cross(axis, helper))
    e2 = np.cross(axis, e1)

    def model(x):  # x: (P, 5) parameter vectors
        a = _unit(axis + x[:, 0:1] * e1 + x[:, 1:2] * e2)
        return a, point + x[:, 2:3] * e1 + x[:, 3:4] * e2, x[:, 4]

    def residuals(x):
        a, q, r = model(x)
        v = xyz[None] - q[:, None, :]
        along = np.matmul(v, a[:, :, None])  # one matrix-vector product per model, as v @ a
        return np.linalg.norm(v - along * a[:, None, :], axis=2) - r[:, None]

    a, q, r = model(least_squares_refit(residuals, np.array([0.0, 0.0, 0.0, 0.0, radius]))[None])
    return a[0], q[0], r[0]


def refit_sphere(xyz, centre, radius):
    def residuals(x):  # x: (P, 4) parameter vectors
        return np.linalg.norm(xyz[None] - x[:, None, :3], axis=2) - x[:, 3:4]

    x = least_squares_refit(residuals, np.r_[centre, radius])
    return x[:3], float(x[3])


def curved_ransac(xyz: np.ndarray, normals, kind: str, params: RansacParameters, seed: int = 0,
                  weighted: bool = True, gap_m: float = 1.5) -> Tuple[np.ndarray, List[Dict[str, object]]]:
    """Iterative RANSAC for 'cylinder' or 'sphere' on one building's curved points (local coords).

    weighted=False is the paper's conventional RANSAC (W = 1); weighted adds the distance and normal
    weights of the multi-cue score and the normal test. Points near an accepted primitive that no new
    primitive of min_points takes join it. Returns a label per point (-1 = rejected, for the planar
    path) and per primitive its params dict (RoofPrimitive conventions) with 'rmse_m'.
    """
    rng = np.random.default_rng(seed)
    deadline = time.monotonic() + params.max_seconds_per_building
    labels = np.full(len(xyz), -1, np.int64)
    found: List[Dict[str, object]] = []
    models = []
    remaining = np.arange(len(xyz))
    failures = 0
    use_normals = normals if weighted else None
    min_points = curved_min_points(xyz[:, :2], params)
    while len(remaining) >= min_points and failures < 3 and time.monotonic() < deadline:
        pts = xyz[remaining]
        nrm = None if use_normals is None else use_normals[remaining]
        best = _best_curved_hypothesis(pts, nrm, normals, remaining, kind, params, rng, weighted, deadline)
        if best is None:
            failures += 1
            continue
        model, inl = _refine(pts, nrm, kind, best, params, rng)
        if len(inl) >= min_points:
            parts = connected_parts(pts[inl, :2], gap_m)
            inl = inl[parts == int(np.argmax(np.bincount(parts)))]
        if len(inl) < min_points or not (params.min_radius_m <= model[-1] <= params.max_radius_m):
            failures += 1
            continue
        if arc_extent_deg(pts[inl], kind, model) < params.curved_min_arc_deg:
            failures += 1  # a barely bent patch across several vaults or a flat part, not a curved roof
            continue
        same = same_roof(kind, model, models)
        if same >= 0:  # the smeared base of a fitted dome (or eave of a vault) is that roof, not a second one
            labels[remaining[inl]] = same
            remaining = np.delete(remaining, inl)
            continue
        labels[remaining[inl]] = len(found)
        found.append(_describe(pts[inl], kind, model))
        models.append(model)
        remaining = np.delete(remaining, inl)
        failures = 0
    if models and len(remaining):  # leftovers of a fitted roof (noise, edges) join it when close
        dist = np.stack([_model_distance(xyz[remaining], None, kind, m)[0] for m in models], axis=1)
        j = np.argmin(dist, axis=1)
        close = dist[np.arange(len(remaining)), j] < LEFTOVER_JOIN_THRESHOLDS * params.distance_threshold_m
        labels[remaining[close]] = j[close]
    return labels, found


def curved_min_points(xy: np.ndarray, params: RansacParameters) -> int:
    """Fewest points of a curved primitive among a building's curved points xy (plan).

    A second vault or dome of one building is a real part of it, not a sliver of noise, so it holds
    curved_min_share of the points; but a part covering curved_min_area_m2 is real whatever its
    share, or no bay of a shed of five vaults (a fifth of the points each) would ever be fitted.
    """
    cells = np.unique(np.floor(xy).astype(np.int64), axis=0) if len(xy) else np.zeros((0, 2))
    density = len(xy) / max(len(cells), 1)  # points per occupied 1 m cell: voids do not dilute it
    share = params.curved_min_share * len(xy)
    return max(params.min_points, CURVED_PARAMETERS, int(min(share, params.curved_min_area_m2 * density)))


def same_roof(kind, model, models, max_axis_angle_deg: float = 20.0) -> int:
    """Index of the fitted primitive whose plan footprint holds the new one's centre (sphere) or axis
    (a parallel cylinder), -1 if none: two curved roofs of one building stand side by side."""
    for j, m in enumerate(models):
        if kind == "sphere":
            if np.hypot(*(model[0][:2] - m[0][:2])) < m[1]:
                return j
            continue
        axis = m[0][:2] / max(np.linalg.norm(m[0][:2]), 1e-9)
        if abs(float(_unit(model[0]) @ _unit(m[0]))) < np.cos(np.radians(max_axis_angle_deg)):
            continue
        v = model[1][:2] - m[1][:2]
        if abs(float(v[0] * axis[1] - v[1] * axis[0])) < m[2]:
            return j
    return -1


def _best_curved_hypothesis(pts, nrm, normals, remaining, kind, params, rng, weighted, deadline):
    tree = cKDTree(pts)
    axis_normals = None if normals is None else normals[remaining]
    candidates = global_axes(pts, axis_normals) if kind == "cylinder" else None
    best, best_score = None, 0.0
    for _ in range(max(1, params.iterations // params.batch_size)):
        if kind == "cylinder":
            axes, points, radius, valid = cylinder_hypotheses(pts, axis_normals, tree, rng, params.batch_size,
                                                              params, candidates)
            axes, points, radius = axes[valid], points[valid], radius[valid]
            dist = lambda q, n: cylinder_distance(q, axes, points, radius, n)  # noqa: E731
        else:
            centres, radius, valid = sphere_hypotheses(pts, tree, rng, params.batch_size, params)
            centres, radius = centres[valid], radius[valid]
            dist = lambda q, n: sphere_distance(q, centres, radius, n)  # noqa: E731
        if valid.any():
            scores = _scores(pts, nrm, dist, params, weighted, int(valid.sum()))
            j = int(np.argmax(scores))
            if scores[j] > best_score:
                best_score = scores[j]
                best = (axes[j], points[j], radius[j]) if kind == "cylinder" else (centres[j], radius[j])
        if time.monotonic() > deadline:
            break
    return best


def _model_distance(pts, nrm, kind, model):
    if kind == "cylinder":
        d, c = cylinder_distance(pts, model[0][None], model[1][None], np.array([model[2]]), nrm)
    else:
        d, c = sphere_distance(pts, model[0][None], np.array([model[1]]), nrm)
    return d[:, 0], None if c is None else c[:, 0]


def _refine(pts, nrm, kind, model, params: RansacParameters, rng):
    """Two rounds of least-squares refit on the inliers (a random subset of them when many)."""
    def inliers(m):
        d, c = _model_distance(pts, nrm, kind, m)
        ok = d < params.distance_threshold_m
        if c is not None:
            ok &= normal_agrees(c, params.max_normal_angle_deg)
        return np.flatnonzero(ok)

    for _ in range(2):
        inl = inliers(model)
        if len(inl) < CURVED_PARAMETERS:
            break
        fit = inl if len(inl) <= _REFIT_POINTS else rng.choice(inl, _REFIT_POINTS, replace=False)
        model = refit_cylinder(pts[fit], *model) if kind == "cylinder" else refit_sphere(pts[fit], *model)
    return model, inliers(model)


def arc_extent_deg(pts, kind, model) -> float:
    """Angle the points span on the primitive: across the axis of a cylinder, from the top of a
    sphere down to its lowest points and back (2 x the polar angle), robust to a few outliers."""
    if kind == "sphere":
        v = pts - model[0]
        polar = np.degrees(np.arccos(np.clip(v[:, 2] / np.maximum(np.linalg.norm(v, axis=1), 1e-9), -1, 1)))
        return 2.0 * float(np.percentile(polar, ARC_KEPT_PERCENT)) if len(pts) else 0.0
    axis, point, _ = model
    e1 = _unit(np.cross(axis, [0.0, 0.0, 1.0]) if abs(axis[2]) < 0.9 else np.cross(axis, [1.0, 0.0, 0.0]))
    e2 = np.cross(axis, e1)
    v = pts - point
    angle = np.degrees(np.arctan2(v @ e2, v @ e1))
    angle = (angle - np.median(angle) + 180.0) % 360.0 - 180.0  # centred on the roof's middle
    tail = (100.0 - ARC_KEPT_PERCENT) / 2.0
    return float(np.percentile(angle, 100.0 - tail) - np.percentile(angle, tail)) if len(pts) else 0.0


def _describe(pts, kind, model) -> Dict[str, object]:
    if kind == "sphere":
        centre, radius = model
        rmse = float(np.sqrt(np.mean((np.linalg.norm(pts - centre, axis=1) - radius) ** 2)))
        return {"center": np.asarray(centre, float), "radius": float(radius), "rmse_m": rmse}
    axis, point, radius = model
    if axis[0] < 0 or (axis[0] == 0 and axis[1] < 0):
        axis = -axis
    t = (pts - point) @ axis
    point = point + axis * np.median(t)  # anchor the axis point mid-roof
    t = (pts - point) @ axis
    v = pts - point
    rmse = float(np.sqrt(np.mean((np.linalg.norm(v - np.outer(t, axis), axis=1) - radius) ** 2)))
    return {"axis_point": point, "axis_dir": axis, "radius": float(radius),
            "t_min": float(t.min()), "t_max": float(t.max()), "rmse_m": rmse}
