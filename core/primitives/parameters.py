"""Parameters of roof primitive fitting (stage 6), shared by the planar, curved and baseline fitters."""
from __future__ import annotations

from dataclasses import dataclass

from ..thresholds import WALL_SLOPE_DEG

# Connectivity of a plane's points is read on a grid of cells gap_m wide, coarser on a huge roof so
# that it has at most this many cells along its longer side.
COMPONENT_GRID_MAX_CELLS = 4000.0


@dataclass
class RansacParameters:
    """Metre/degree defaults for satellite-stereo roofs after the paper's smoothing (0.15-0.3 m RMS
    left of 0.3-0.5 m raw); for unsmoothed clouds raise the threshold (0.8 m, sigma_dis 0.5 m,
    MSE 0.25 m2); for airborne lidar lower it (0.15 m, sigma_dis 0.1 m, MSE 0.01 m2).

    The multi-cue weights follow the paper (section 4.2):
    W = exp(-d^2 / sigma_dis^2) * exp(-|n(p) - n(a)|^2 / sigma_nv^2) * exp(-|c(p) - c(a)|^2 / sigma_rgb^2).
    """
    distance_threshold_m: float = 0.5     # inlier indicator I(p, a): point-model distance below this
    sigma_dis_m: float = 0.35             # trade-off of the distance weight
    sigma_nv: float = 0.2                 # trade-off of the normal weight (on unit-vector differences)
    sigma_rgb: float = 0.25               # trade-off of the colour weight (colours in [0, 1])
    max_normal_angle_deg: float = 35.0    # multi-cue inliers also agree with the model normal
    sloped_member_angle_deg: float = 25.0  # ... and a new sloped plane's members within this
    max_normal_spread_deg: float = 20.0   # median normal disagreement of a plane's points at most this
    iterations: int = 512                 # hypotheses at most per extracted primitive
    batch_size: int = 128                 # hypotheses scored together in one matrix operation
    confidence: float = 0.99              # adaptive stop once a better hypothesis is this unlikely
    min_points: int = 30                  # minimum points of one roof primitive (level-0 points)
    levels: int = 3                       # pyramid levels (1 = level 0 only)
    cell_size_m: float = 0.5              # level-0 grid cell; level l pools 2 x 2 cells: cell_size_m * 2^l
    min_level_points: int = 150           # a coarser level is built only with at least this many points
    min_coarse_points: int = 10           # a plane found on a coarser level has at least this many of its points
    segmented_ratio: float = 0.95         # a level stops once this share of its points is fitted
    max_plane_mse_m2: float = 0.12        # a level stops when its best plane is worse than this
    coarse_strictness: float = 0.8        # thresholds x this (and min points / this) per level up
    sample_neighbours: int = 24           # minimal sets drawn from a seed's k nearest neighbours
    normal_neighbours: int = 16           # k of the k-NN normals when none are given
    component_gap_factor: float = 2.5     # a plane's inliers are connected within this x spacing
    assign_leftovers: bool = True         # unfitted points join the nearest compatible primitive
    flat_max_slope_deg: float = 6.0       # planes of points labelled flat are at most this steep, and
    #                                       flatter planes of any pass label their points flat
    sloped_min_slope_deg: float = 0.0     # planes of points labelled sloped are at least this steep
    max_slope_deg: float = WALL_SLOPE_DEG  # steeper planes are walls or smeared roof edges, not roofs
    min_width_m: float = 2.0              # narrower long strips are rounded ridges or smeared edges, not roofs
    min_radius_m: float = 1.0             # curved primitives outside these radii are rejected
    max_radius_m: float = 60.0
    curved_min_arc_deg: float = 45.0      # a curved primitive's points span at least this arc (rise >= span / 10)
    curved_min_share: float = 0.2         # a curved primitive holds at least this share of its shape's points
    curved_min_area_m2: float = 50.0      # ... or covers this plan area (one bay of a shed of many vaults)
    max_primitives_per_building: int = 60
    max_seconds_per_building: float = 10.0
    score_sample_points: int = 6000       # hypotheses are scored on at most this many points
