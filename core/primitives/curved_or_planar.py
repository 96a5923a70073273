"""Curved against planar on geometric evidence, with the network as the prior.

A stereo matching window rounds a hip's or a gable's ridges and eaves, and correlated noise bends its
faces, so the network may call it a dome or a vault and a sphere or cylinder fits it about as well as
its planes do (under this noise, residuals do not tell them apart: measured and given up). What still
tells them apart:
- a dome's cap covers a disc in plan, a hip's or gable's points a rectangle (`plan_roundness`);
- the network's own doubt: its probability of "cylindrical" is lower on the pitched roofs it takes for
  vaults than on vaults.
The curved primitive then becomes the planes RANSAC finds on its points; the evidence and the choice
are recorded on the primitive (`RoofPrimitive.extra`).
"""
from __future__ import annotations

import numpy as np
from scipy.spatial import ConvexHull, QhullError

# A dome's cap covers a disc in plan (isoperimetric quotient 4 pi area / perimeter^2 = 1; a regular
# octagon 0.948, a hexagon 0.907, a square 0.785, an oblong hip or gable less): a "sphere" fitted to
# a rounded hip or gable covers its rectangle. Measured on the robustness scenes' fitted spheres
# (benchmarks/bench_robustness.py kinds x training presets): domes 0.967-0.996, hips, gables and
# flat roofs 0.61-0.93.
DOME_MIN_ROUNDNESS = 0.95
# The network's mean probability of "cylindrical" over a vault's points: on the robustness scenes
# (training presets) 0.74-1.00 for all but 4 of ~90 true vaults, 0.39-0.67 for most pitched and flat
# roofs it called vaults. Below it, a cylinder becomes the planes RANSAC finds on its points when they
# hold at least PLANES_MIN_SHARE of them (else no planar alternative stands, and it stays curved).
# Measured trade: 2 of ~90 true vaults (0.53-0.55) become planes, 14 of 18 pitched or flat roofs
# taken for vaults get their planes back.
CURVED_MIN_CONFIDENCE = 0.6
PLANES_MIN_SHARE = 0.6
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
