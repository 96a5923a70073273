"""Curved against planar on geometric evidence: is a fitted vault really a rounded gable?

A stereo matching window of sigma s rounds a gable's ridge over about +-2 s, and correlated noise
bends its slopes, so the network (and a cylinder fit) may take the gable for a vault. The two still
differ across the roof: a vault's cross-section is an arc whose slope changes all the way across; a
gable's is two straight lines, rounded only near the ridge. Across the cylinder's axis the points'
heights are binned (a median along the axis averages correlated noise out), and two profiles are
fitted: an arc, and a ridge of two lines blurred by a Gaussian window of sigma at most
MAX_MATCHING_WINDOW_M. The primitive becomes the ridge's planes only when the ridge explains the
profile clearly better; the ridge's fit undoes the blur, so its planes meet in a sharp ridge.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Optional

import numpy as np
from scipy.optimize import least_squares
from scipy.spatial import ConvexHull, QhullError
from scipy.special import erf

PROFILE_BIN_M = 0.5               # width of a cross-section bin
MIN_BIN_POINTS = 3                # a bin's median needs at least this many points
MIN_PROFILE_BINS = 8              # fewer usable bins: no evidence, the primitive stays curved
EAVE_MARGIN_M = 1.0               # the outermost metre each side is eave and wall smear, not roof
MAX_MATCHING_WINDOW_M = 1.5       # sigma of the widest matching window of the noise family
MIN_PLANE_WIDTH_M = 1.5           # a ridge whose one side is narrower is a shed (one plane)
PROFILE_LOSS_SCALE_M = 0.1        # soft-L1 scale of the profile fits (binned medians, a few cm apart)
RIDGE_PREFERRED_RATIO = 0.75      # the ridge's RMS must be below this x the arc's to replace the vault


@dataclass
class ProfileChoice:
    """The two fits of one cross-section and the choice between them (both scores recorded)."""
    arc_rmse_m: float
    ridge_rmse_m: float
    planar: bool
    ridge_u_m: float              # ridge position across the axis (from the axis point)
    ridge_z_m: float              # sharp ridge height (local coordinates)
    slopes: tuple                 # dz/du of the side below and above the ridge
    window_sigma_m: float         # the matching window the ridge fit found


def cross_section(xyz: np.ndarray, axis_dir, axis_point):
    """(u, z): horizontal distance across the axis (from the axis point) and height of each point."""
    a = np.asarray(axis_dir, float)[:2]
    a = a / max(np.linalg.norm(a), 1e-12)
    across = np.array([-a[1], a[0]])
    return (xyz[:, :2] - np.asarray(axis_point, float)[:2]) @ across, xyz[:, 2]


def binned_profile(u: np.ndarray, z: np.ndarray, bin_m: float = PROFILE_BIN_M):
    """Bin centres, median heights and counts of the bins of MIN_BIN_POINTS or more points."""
    if len(u) == 0:
        return np.zeros(0), np.zeros(0), np.zeros(0, np.int64)
    b = np.floor((u - u.min()) / bin_m).astype(np.int64)
    order = np.lexsort((z, b))
    b, zs = b[order], z[order]
    first = np.flatnonzero(np.r_[True, b[1:] != b[:-1]])
    counts = np.diff(np.r_[first, len(b)])
    mid_lo = first + (counts - 1) // 2  # the median of a sorted run: mean of its middle pair
    mid_hi = first + counts // 2
    median = 0.5 * (zs[mid_lo] + zs[mid_hi])
    keep = counts >= MIN_BIN_POINTS
    centres = u.min() + (b[first] + 0.5) * bin_m
    return centres[keep], median[keep], counts[keep]


def blurred_ridge(u, h, u0, mean_slope, half_turn, sigma):
    """Two lines meeting at (u0, h) with slopes mean_slope -+ half_turn, seen through a Gaussian
    window of sigma: E|d + sigma xi| = d erf(d / (sigma sqrt 2)) + sigma sqrt(2/pi) exp(-d^2 / 2 sigma^2)."""
    d = u - u0
    folded = d * erf(d / (sigma * np.sqrt(2.0))) + sigma * np.sqrt(2.0 / np.pi) * np.exp(-0.5 * (d / sigma) ** 2)
    return h + mean_slope * d + half_turn * folded


def arc(u, zc, uc, radius):
    """Upper half of a circle across the axis (a window leaves an arc an arc, a little lower)."""
    return zc + np.sqrt(np.maximum(radius ** 2 - (u - uc) ** 2, 0.0))


def _weighted_rmse(res, w) -> float:
    return float(np.sqrt(np.sum(w * res ** 2) / max(np.sum(w), 1e-12)))


def fit_arc(u, z, w, radius0: float, uc0: float):
    zc0 = float(np.max(z)) - radius0
    x0 = np.array([zc0, uc0, max(radius0, float(np.ptp(u)) / 2 + 0.1)])
    sol = least_squares(lambda x: np.sqrt(w) * (arc(u, *x) - z), x0, loss="soft_l1",
                        f_scale=PROFILE_LOSS_SCALE_M)
    return sol.x, _weighted_rmse(arc(u, *sol.x) - z, w)


def fit_ridge(u, z, w):
    """The blurred two-line ridge of best fit, started from the highest bin."""
    top = int(np.argmax(z))
    u0 = float(u[top])
    left, right = u < u0, u > u0
    s_left = np.polyfit(u[left], z[left], 1)[0] if left.sum() >= 2 else 0.0
    s_right = np.polyfit(u[right], z[right], 1)[0] if right.sum() >= 2 else 0.0
    x0 = np.array([float(z[top]), u0, 0.5 * (s_left + s_right), 0.5 * (s_right - s_left), 0.5])
    lo = [-np.inf, float(u.min()), -np.inf, -np.inf, 0.05]
    hi = [np.inf, float(u.max()), np.inf, np.inf, MAX_MATCHING_WINDOW_M]
    x0 = np.clip(x0, np.array(lo) + 1e-9, np.array(hi) - 1e-9)
    sol = least_squares(lambda x: np.sqrt(w) * (blurred_ridge(u, *x) - z), x0, loss="soft_l1",
                        f_scale=PROFILE_LOSS_SCALE_M, bounds=(lo, hi))
    return sol.x, _weighted_rmse(blurred_ridge(u, *sol.x) - z, w)


def vault_or_ridge(xyz: np.ndarray, axis_dir, axis_point, radius: float,
                   ratio: float = RIDGE_PREFERRED_RATIO) -> Optional[ProfileChoice]:
    """Both fits of a cylinder's points' cross-section and the choice; None without enough evidence."""
    u, z = cross_section(xyz, axis_dir, axis_point)
    if len(u) == 0:
        return None
    lo, hi = np.percentile(u, [1.0, 99.0])
    inner = (u > lo + EAVE_MARGIN_M) & (u < hi - EAVE_MARGIN_M)
    centres, heights, counts = binned_profile(u[inner], z[inner])
    if len(centres) < MIN_PROFILE_BINS:
        return None
    w = counts.astype(float)
    arc_x, arc_rmse = fit_arc(centres, heights, w, float(radius), 0.0)
    ridge_x, ridge_rmse = fit_ridge(centres, heights, w)
    h, u0, m, k, sigma = (float(v) for v in ridge_x)
    return ProfileChoice(arc_rmse, ridge_rmse, bool(ridge_rmse < ratio * arc_rmse), u0, h,
                         (m - k, m + k), sigma)



# A dome's cap covers a disc in plan (isoperimetric quotient 4 pi area / perimeter^2 = 1; a regular
# octagon 0.948, a hexagon 0.907, a square 0.785, an oblong hip or gable less): a "sphere" fitted to
# a rounded hip or gable covers its rectangle. Measured on the robustness scenes' fitted spheres
# (benchmarks/bench_robustness.py kinds x training presets): domes 0.967-0.996, hips, gables and
# flat roofs 0.61-0.93.
DOME_MIN_ROUNDNESS = 0.95
ROUNDNESS_TRIM_PERCENT = 99.0     # the farthest 1 % of points (stray eave points) do not shape the hull


def plan_roundness(xy: np.ndarray, centre_xy) -> float:
    """Isoperimetric quotient of the convex hull of a sphere's points in plan (0 when degenerate)."""
    if len(xy) < 3:
        return 0.0
    v = xy - np.asarray(centre_xy, float)[:2]
    r = np.hypot(v[:, 0], v[:, 1])
    v = v[r <= np.percentile(r, ROUNDNESS_TRIM_PERCENT)]
    try:
        hull = ConvexHull(v)
    except QhullError:  # collinear points: no area
        return 0.0
    return float(4.0 * np.pi * hull.volume / hull.area ** 2)  # 2-D hull: volume is area, area perimeter
