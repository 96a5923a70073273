"""Level-0 clean-up of a plane segmentation: merge coplanar fragments, give each point its nearest
compatible plane, split planes that span separate roofs (connected-component check), refit.

Satellite noise is spatially correlated, so RANSAC can cut one roof face into parallel slivers;
merging adjacent, nearly coplanar planes whose joint fit is as good as the parts undoes that.
"""
from __future__ import annotations

import numpy as np
from scipy import ndimage
from scipy.spatial import cKDTree

from .multicue_ransac import connected_parts, multicue_weights, normal_agrees, plausible_plan_shape
from .parameters import COMPONENT_GRID_MAX_CELLS, RansacParameters


def plane_moments(xyz, labels, k, weights=None):
    """Count (or weight sum), sum and sum of outer products of each plane's points, weighted when
    weights are given (for joint fits and refits of all planes without a loop over planes)."""
    sel = labels >= 0
    return _grouped_moments(MomentTerms(xyz[sel], labels[sel]), k, None if weights is None else weights[sel])


class MomentTerms:
    """Per-point terms of the moments (coordinates, the 6 distinct products, bincount indices over
    (plane, component)), computed once for the refits that only change the weights."""

    def __init__(self, p, lab):
        self.p, self.lab = p, lab
        i, j = np.triu_indices(3)
        self.p6 = p[:, i] * p[:, j]
        self.idx3 = (lab[:, None] * 3 + np.arange(3)).reshape(-1)
        self.idx6 = (lab[:, None] * 6 + np.arange(6)).reshape(-1)


_SYMMETRIC = np.array([0, 1, 2, 1, 3, 4, 2, 4, 5])  # 3 x 3 entries from the 6 distinct products


def _grouped_moments(t: MomentTerms, k, w=None):
    w = np.ones(len(t.p)) if w is None else w
    count = np.bincount(t.lab, w, minlength=k).astype(float)
    s1 = np.bincount(t.idx3, (t.p * w[:, None]).reshape(-1), minlength=3 * k).reshape(k, 3)
    s6 = np.bincount(t.idx6, (t.p6 * w[:, None]).reshape(-1), minlength=6 * k).reshape(k, 6)
    return count, s1, s6[:, _SYMMETRIC].reshape(k, 3, 3)


def _fit_from_moments(count, s1, s2):
    """Smallest eigenvalue (= plane MSE) and normal of the points summarised by the moments."""
    m = s1 / np.maximum(count, 1)[..., None]
    cov = s2 / np.maximum(count, 1)[..., None, None] - m[..., :, None] * m[..., None, :]
    w, v = np.linalg.eigh(cov)
    return np.maximum(w[..., 0], 0.0), v[..., :, 0]


def _noise_bump(count, s1, s2, normal, a, b, params: RansacParameters, max_share: float = 0.25,
                max_rms_factor: float = 2.0):
    """Pairs where the smaller plane is a patch of correlated noise on the larger one: it holds at most
    max_share of the larger plane's points and lies within max_rms_factor x the threshold (RMS) of it."""
    big = np.where(count[a] >= count[b], a, b)
    small = np.where(count[a] >= count[b], b, a)
    n = normal[big]
    d = -np.einsum("pi,pi->p", n, s1[big]) / np.maximum(count[big], 1)[:, None].reshape(-1)
    c = np.maximum(count[small], 1)
    ms = (np.einsum("pi,pij,pj->p", n, s2[small], n) + 2.0 * d * np.einsum("pi,pi->p", n, s1[small])) / c + d * d
    return ((count[small] <= max_share * count[big])
            & (np.sqrt(np.maximum(ms, 0.0)) <= max_rms_factor * params.distance_threshold_m))


def plan_neighbours(xyz: np.ndarray, k: int = 6, which=None, tree=None) -> np.ndarray:
    """(N, k) indices of each point's k nearest other points in plan; computed once, used by every
    clean-up step (labels change, neighbourhoods do not). With `which`, only those rows are filled
    (the others point at themselves)."""
    k = int(min(k, len(xyz) - 1))
    if k < 1:
        return np.zeros((len(xyz), 0), np.int64)
    rows = np.arange(len(xyz)) if which is None else np.flatnonzero(which)
    nb = np.repeat(np.arange(len(xyz))[:, None], k, axis=1)
    if len(rows):
        _, found = (cKDTree(xyz[:, :2]) if tree is None else tree).query(xyz[rows, :2], k=k + 1)
        nb[rows] = np.asarray(found).reshape(len(rows), k + 1)[:, 1:]
    return nb


def near_plane_borders(xy: np.ndarray, labels: np.ndarray, cell_m: float) -> np.ndarray:
    """Points in or next to a grid cell holding two labels (unfitted counts as one): the only ones
    whose nearest plane can differ from their own, so the only ones the clean-up must look at."""
    ij = np.floor((xy - xy.min(axis=0)) / cell_m).astype(np.int64)
    shape = ij.max(axis=0) + 1
    key = ij[:, 0] * shape[1] + ij[:, 1]
    span = int(labels.max()) + 2 if len(labels) else 1
    pairs = np.unique(key * span + (labels + 1))  # distinct (cell, label), sorted by cell
    cell = pairs // span
    mixed_keys = np.unique(cell[:-1][cell[1:] == cell[:-1]])
    grid = np.zeros(int(shape[0] * shape[1]), bool)
    grid[mixed_keys] = True
    grid = ndimage.binary_dilation(grid.reshape(shape), structure=np.ones((3, 3), bool)).reshape(-1)
    return grid[key]


def adjacent_plane_pairs(labels, nb):
    """Pairs a < b of planes whose points are k-nearest neighbours in plan, and their contact counts."""
    a = np.repeat(labels, nb.shape[1])
    b = labels[nb.reshape(-1)]
    ok = (a >= 0) & (b >= 0) & (a != b)
    if not ok.any():
        return np.zeros((0, 2), np.int64), np.zeros(0, np.int64)
    return unique_pairs(np.minimum(a[ok], b[ok]), np.maximum(a[ok], b[ok]), int(labels.max()) + 1)


def unique_pairs(a, b, k, weights=None):
    """Distinct pairs (a, b) of ints below k, sorted, with their counts (or summed weights); one
    int64 key per pair (much cheaper to sort than rows)."""
    keys, inverse = np.unique(a.astype(np.int64) * k + b, return_inverse=True)
    counts = np.bincount(inverse.reshape(-1), weights, minlength=len(keys))
    return np.stack([keys // k, keys % k], axis=1), counts.astype(np.int64)


def same_fall(na, nb, min_slope_deg: float, max_azimuth_deg: float = 45.0) -> np.ndarray:
    """Pairs of sloped planes whose downhill directions differ by less than max_azimuth_deg (the
    pieces of one bent face differ by up to about 45 degrees; a hip's faces by 90, a gable's by 180)."""
    ha, hb = na[:, :2], nb[:, :2]
    la, lb = np.linalg.norm(ha, axis=1), np.linalg.norm(hb, axis=1)
    sloped = np.minimum(la, lb) > np.sin(np.radians(min_slope_deg))
    cos_az = np.einsum("pi,pi->p", ha, hb) / np.maximum(la * lb, 1e-12)
    return sloped & (cos_az > np.cos(np.radians(max_azimuth_deg)))


def merge_coplanar_planes(xyz, labels, levels, params: RansacParameters, nb, merge_angle_deg: float = 15.0,
                          mse_ratio: float = 1.5, min_contacts: int = 3):
    """Merge adjacent planes within merge_angle_deg whose joint MSE is within mse_ratio of the parts'
    or below sigma_dis^2 (for sloped pieces falling the same way: within twice the angle and below
    sigma_dis^2), and small noise patches into the plane they sit on (joint MSE within
    max_plane_mse_m2; twice that for a patch within merge_angle_deg, such as a smeared eave strip).

    Merges go best first; moments and contacts of a merged pair are summed, so no point is revisited.
    Returns the new labels and the pyramid level per plane (a merged plane keeps the coarser one).
    """
    levels = np.array(levels, np.int64)
    k = len(levels)
    if k < 2:
        return labels, levels
    count, s1, s2 = plane_moments(xyz, labels, k)
    pairs, contacts = adjacent_plane_pairs(labels, nb)
    target = np.arange(k)
    while len(pairs):
        mse, normal = _fit_from_moments(count, s1, s2)
        a, b = pairs[:, 0], pairs[:, 1]
        joint_mse, _ = _fit_from_moments(count[a] + count[b], s1[a] + s1[b], s2[a] + s2[b])
        parts_mse = (mse[a] * count[a] + mse[b] * count[b]) / np.maximum(count[a] + count[b], 1)
        angle = np.degrees(np.arccos(np.clip(np.abs(np.einsum("pi,pi->p", normal[a], normal[b])), 0, 1)))
        # one plane when the joint fit is as good as the parts, or within the cloud's noise level
        # (correlated satellite noise warps one face into planes a few degrees apart)
        coplanar = (angle < merge_angle_deg) & ((joint_mse <= mse_ratio * parts_mse + 1e-6)
                                                | (joint_mse <= params.sigma_dis_m ** 2))
        # the smoothing bends a small face (flatter at the ridge, steeper at the eave): pieces falling
        # the same way that one plane fits within the noise are one face
        coplanar |= (same_fall(normal[a], normal[b], params.flat_max_slope_deg)
                     & (angle < 2.0 * merge_angle_deg) & (joint_mse <= params.sigma_dis_m ** 2))
        bump = _noise_bump(count, s1, s2, normal, a, b, params)
        # a drooping eave strip (smeared edge) of a face is a bump some degrees off: more MSE allowed
        strip = bump & (angle < merge_angle_deg) & (joint_mse <= 2.0 * params.max_plane_mse_m2)
        ok = ((((coplanar | bump) & (joint_mse <= params.max_plane_mse_m2)) | strip)
              & (contacts >= min_contacts))
        if not ok.any():
            break
        j = np.flatnonzero(ok)[np.argmin(joint_mse[ok])]
        keep, drop = (a[j], b[j]) if count[a[j]] >= count[b[j]] else (b[j], a[j])
        count[keep] += count[drop]
        s1[keep] += s1[drop]
        s2[keep] += s2[drop]
        count[drop] = 0
        levels[keep] = max(levels[keep], levels[drop])
        target[target == drop] = keep
        pairs = np.where(pairs == drop, keep, pairs)
        pairs = np.sort(pairs, axis=1)
        alive = pairs[:, 0] != pairs[:, 1]
        pairs, contacts = unique_pairs(pairs[alive, 0], pairs[alive, 1], k, contacts[alive])
    alive = np.zeros(k, bool)
    alive[np.unique(target)] = True
    new_id = np.cumsum(alive) - 1
    return np.where(labels >= 0, new_id[target[np.maximum(labels, 0)]], -1), levels[alive]


def assign_to_best_plane(xyz, normals, labels, plane_n, plane_d, params: RansacParameters,
                         weighted: bool, nb, which=None) -> np.ndarray:
    """Points `which` (default: unfitted ones) take the best plane among their neighbours' planes:
    the closest one, or with normals the one of highest W = W_dis * W_nv.

    Candidates are a point's own plane and those of its plan neighbours nb (N, k); a candidate must
    be within the distance threshold and, for multi-cue, pass the normal test. A point with no
    compatible candidate keeps its label.
    """
    which = np.flatnonzero(labels < 0 if which is None else which)
    if len(which) == 0 or len(plane_n) == 0 or nb.shape[1] == 0:
        return labels
    cand = np.concatenate([labels[nb[which]], labels[which][:, None]], axis=1)  # (W, k + 1)
    known = cand >= 0
    c = np.maximum(cand, 0)
    dist = np.abs(np.einsum("wi,wki->wk", xyz[which], plane_n[c]) + plane_d[c])
    ok = known & (dist < params.distance_threshold_m)
    cost = dist
    if weighted and normals is not None:
        cos = np.einsum("wi,wki->wk", normals[which], plane_n[c])
        ok &= normal_agrees(cos, params.max_normal_angle_deg)
        # the plane of highest multi-cue weight W, not merely the closest: near the border of two
        # faces the distances tie within the noise, the normals do not
        cost = -multicue_weights(dist, cos, None, params)
    cost = np.where(ok, cost, np.inf)
    rows = np.arange(len(which))
    best = np.argmin(cost, axis=1)
    take = np.isfinite(cost[rows, best])
    out = labels.copy()
    out[which[take]] = cand[rows[take], best[take]]
    return out


def split_disconnected(xyz, labels, gap_m: float, min_points: int, bridge_xy=None):
    """Connected-component check: each plane's connected parts of min_points or more become planes
    of their own (separate roofs are not one plane); smaller parts are unfitted. Returns labels, source plane.

    All planes are labelled in one image: each plane's grid (cells of gap_m from its own corner, as
    connected_parts) is a block of rows of its own, blocks one empty row apart.
    """
    k = int(labels.max()) + 1 if len(labels) else 0
    members = np.flatnonzero(labels >= 0)
    lab = labels[members]
    count = np.bincount(lab, minlength=k)
    members, lab = members[count[lab] >= 3], lab[count[lab] >= 3]
    if len(members) == 0:
        return np.full(len(labels), -1, np.int64), np.zeros(0, np.int64)
    order = np.argsort(lab, kind="stable")
    members, lab = members[order], lab[order]
    xy = xyz[members, :2]
    planes, starts = np.unique(lab, return_index=True)
    lo = np.zeros((k, 2))
    lo[planes] = np.minimum.reduceat(xy, starts, axis=0)
    extent = np.zeros(k)
    extent[planes] = np.max(np.maximum.reduceat(xy, starts, axis=0) - lo[planes], axis=1)
    gap = np.maximum(np.maximum(gap_m, extent / COMPONENT_GRID_MAX_CELLS), 1e-6)  # as connected_parts
    ij = np.floor((xy - lo[lab]) / gap[lab, None]).astype(np.int64)
    size = np.zeros((k, 2), np.int64)
    size[planes] = np.maximum.reduceat(ij, starts, axis=0) + 1
    offset = np.cumsum(size[:, 0] + 1) - (size[:, 0] + 1)
    if bridge_xy is not None and len(bridge_xy) or (offset[-1] + size[-1, 0]) * size[:, 1].max() > 16_000_000:
        return _split_disconnected_per_plane(xyz, labels, gap_m, min_points, bridge_xy)
    grid = np.zeros((int(offset[-1] + size[-1, 0]), int(size[:, 1].max())), bool)
    rows = offset[lab] + ij[:, 0]
    grid[rows, ij[:, 1]] = True
    image, _ = ndimage.label(grid, structure=np.ones((3, 3), bool))
    part = image[rows, ij[:, 1]]
    sizes = np.bincount(part)
    kept = sizes >= min_points
    kept[0] = False
    new_id = np.cumsum(kept) - 1
    out = np.full(len(labels), -1, np.int64)
    take = kept[part]
    out[members[take]] = new_id[part[take]]
    source = np.zeros(int(kept.sum()), np.int64)
    source[new_id[part[take]]] = lab[take]
    return out, source


def _split_disconnected_per_plane(xyz, labels, gap_m: float, min_points: int, bridge_xy=None):
    """split_disconnected plane by plane: with bridge points, or when one image would be too big."""
    out = np.full(len(labels), -1, np.int64)
    source = []
    for k in range(int(labels.max()) + 1 if len(labels) else 0):
        members = np.flatnonzero(labels == k)
        if len(members) < 3:
            continue
        parts = connected_parts(xyz[members, :2], gap_m, bridge_xy)
        for part in np.flatnonzero(np.bincount(parts) >= min_points):
            out[members[parts == part]] = len(source)
            source.append(k)
    return out, np.array(source, np.int64)


def refit_all(xyz, labels, normals=None, params: RansacParameters = None):
    """Plane per label: normals (K, 3), offsets (K,). Least squares, then with params two refits
    weighted by W = W_dis * W_nv to the previous fit, so that the few points of a neighbouring face
    or a smeared edge a plane holds do not tilt it (an unweighted refit drifts flatter on hips).
    All planes at once from their (weighted) moments."""
    k = int(labels.max()) + 1 if len(labels) else 0
    if k == 0:
        return np.zeros((0, 3)), np.zeros(0)
    sel = labels >= 0
    terms = MomentTerms(xyz[sel], labels[sel])
    lab = terms.lab
    nrm = None if normals is None else normals[sel]
    count, s1, s2 = _grouped_moments(terms, k)
    _, n = _fit_from_moments(count, s1, s2)
    n = n * np.where(n[:, 2:3] < 0, -1.0, 1.0)
    d = -np.einsum("ki,ki->k", n, s1) / np.maximum(count, 1)
    robust = count > 3  # a minimal set is not reweighted
    for _ in range(2 if params is not None else 0):
        dist = np.abs(np.einsum("ij,ij->i", terms.p, n[lab]) + d[lab])
        cos = None if nrm is None else np.einsum("ij,ij->i", nrm, n[lab])
        wc, w1, w2 = _grouped_moments(terms, k, multicue_weights(dist, cos, None, params))
        _, wn = _fit_from_moments(wc, w1, w2)
        wn = wn * np.where(wn[:, 2:3] < 0, -1.0, 1.0)
        ok = robust & (wc > 1e-12)
        n = np.where(ok[:, None], wn, n)
        d = np.where(ok, -np.einsum("ki,ki->k", wn, w1) / np.maximum(wc, 1e-12), d)
    return n.reshape(-1, 3), d


def drop_implausible_planes(xyz, labels, levels, plane_n, plane_d, slope_range_deg, min_width_m: float):
    """Planes whose refit left the slope range, or long strips narrower than min_width_m, lose their points."""
    lo, hi = slope_range_deg
    nz = plane_n[:, 2] if len(plane_n) else np.zeros(0)
    keep = (nz >= np.cos(np.radians(hi)) - 1e-9) & (nz <= np.cos(np.radians(lo)) + 1e-9)
    keep &= np.array([plausible_plan_shape(xyz[labels == k, :2], min_width_m) for k in range(len(nz))], bool)
    if keep.all():
        return labels, levels, plane_n, plane_d
    new_id = np.where(keep, np.cumsum(keep) - 1, -1)
    labels = np.where(labels >= 0, new_id[np.maximum(labels, 0)], -1)
    return labels, levels[keep], plane_n[keep], plane_d[keep]


def finish_planes(xyz, normals, labels, levels, params: RansacParameters, weighted: bool, gap_m: float,
                  slope_range_deg=(0.0, 90.0), bridge_xy=None, tree=None):
    """The clean-up sequence on level-0 points; returns labels, normals, offsets, levels."""
    robust = params if weighted else None  # plain RANSAC refits by least squares
    border = near_plane_borders(xyz[:, :2], labels, max(gap_m, 0.5))
    nb = plan_neighbours(xyz, which=border, tree=tree)
    labels, levels = merge_coplanar_planes(xyz, labels, levels, params, nb)
    labels, source = split_disconnected(xyz, labels, gap_m, 3, bridge_xy)
    levels = levels[source] if len(source) else np.zeros(0, np.int64)
    plane_n, plane_d = refit_all(xyz, labels, normals, robust)
    if len(plane_n) and params.assign_leftovers:  # each point to its nearest compatible plane
        labels = assign_to_best_plane(xyz, normals, labels, plane_n, plane_d, params, weighted, nb,
                                      which=border)
    labels, source = split_disconnected(xyz, labels, gap_m, params.min_points, bridge_xy)
    levels = levels[source] if len(source) else np.zeros(0, np.int64)
    plane_n, plane_d = refit_all(xyz, labels, normals, robust)
    if len(plane_n) and params.assign_leftovers:
        labels = assign_to_best_plane(xyz, normals, labels, plane_n, plane_d, params, weighted, nb)
        # planes an unfitted strip kept apart touch now: merge what is coplanar once more (the strip
        # was border already, so its neighbours are known)
        labels, levels = merge_coplanar_planes(xyz, labels, levels, params, nb)
        plane_n, plane_d = refit_all(xyz, labels, normals, robust)
    labels, levels, plane_n, plane_d = drop_implausible_planes(xyz, labels, levels, plane_n, plane_d,
                                                               slope_range_deg, params.min_width_m)
    return labels, plane_n, plane_d, levels
