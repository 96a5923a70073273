"""Roof pre-processing: MLS smoothing, median filtering and hole filling on small synthetic roofs."""
from __future__ import annotations

import numpy as np
import pytest

from roofrecon.core.errors import Canceled, RoofReconError
from roofrecon.core.preparation.smoothing import fill_holes, median_filter_heights, moving_least_squares
from roofrecon.core.progress import Progress

X0, Y0 = 400000.0, 6000000.0


def roof(w=20.0, d=20.0, spacing=0.4, slope=0.0, z0=30.0, noise=0.3, seed=0, x0=0.0, y0=0.0):
    gx, gy = np.meshgrid(np.arange(0, w, spacing), np.arange(0, d, spacing))
    x, y = gx.ravel() + x0, gy.ravel() + y0
    truth = z0 + slope * x
    rng = np.random.default_rng(seed)
    return np.c_[x + X0, y + Y0, truth + rng.normal(0, noise, x.size)], truth


def rms(a):
    return float(np.sqrt(np.mean(np.square(a))))


def test_mls_reduces_noise_without_biasing_a_sloped_roof():
    xyz, truth = roof(slope=0.6)
    smoothed = moving_least_squares(xyz, radius_m=1.5)
    assert np.array_equal(smoothed[:, :2], xyz[:, :2])
    assert rms(smoothed[:, 2] - truth) < 0.5 * rms(xyz[:, 2] - truth)
    assert abs(np.mean(smoothed[:, 2] - truth)) < 0.02
    with pytest.raises(RoofReconError):
        moving_least_squares(xyz, order=3)


def test_mls_keeps_a_roof_step_and_other_clusters_apart():
    low, t_low = roof(w=10, z0=30.0, noise=0.1)
    high, t_high = roof(w=10, z0=34.0, noise=0.1, x0=10.0)     # a 4 m step at x = 10
    xyz = np.concatenate([low, high])
    truth = np.concatenate([t_low, t_high])
    smoothed = moving_least_squares(xyz, radius_m=1.5)
    assert np.abs(smoothed[:, 2] - truth).max() < 0.5          # the height band keeps levels apart
    # Same height, different clusters: no exchange even with a huge height band.
    a, _ = roof(w=10, z0=30.0, noise=0.0)
    b, _ = roof(w=10, z0=31.0, noise=0.0, x0=10.4)
    ids = np.r_[np.zeros(len(a), int), np.ones(len(b), int)]
    both = np.concatenate([a, b])
    apart = moving_least_squares(both, 1.5, cluster_id=ids, height_band_m=10.0)
    assert np.allclose(apart[:, 2], both[:, 2], atol=1e-6)
    mixed = moving_least_squares(both, 1.5, height_band_m=10.0)
    assert np.abs(mixed[:, 2] - both[:, 2]).max() > 0.1       # without ids they would mix


def test_mls_progress_and_cancel():
    xyz, _ = roof(w=60, d=60, spacing=0.25)                      # > one chunk
    reports = []
    moving_least_squares(xyz, progress=Progress(reports.append))
    assert len(reports) >= 2 and reports[-1] == pytest.approx(1.0)
    with pytest.raises(Canceled):
        moving_least_squares(xyz, progress=Progress(is_canceled=lambda: True))


def test_median_filter_removes_spikes():
    xyz, truth = roof(noise=0.02)
    spikes = np.arange(0, len(xyz), 97)
    xyz[spikes, 2] += 1.2                                        # inside the height band
    filtered = median_filter_heights(xyz, radius_m=1.0)
    assert np.abs(filtered[spikes, 2] - truth[spikes]).max() < 0.1
    assert np.abs(filtered[:, 2] - truth).max() < 0.15


def test_fill_holes_fills_an_enclosed_void_only():
    xyz, _ = roof(w=30, d=30, spacing=0.5, slope=0.2, noise=0.0)
    local = xyz[:, :2] - [X0, Y0]
    hole = (np.abs(local[:, 0] - 15) < 2.5) & (np.abs(local[:, 1] - 15) < 2.5)       # 5 m x 5 m
    bay = (local[:, 0] < 4) & (np.abs(local[:, 1] - 8) < 2)                             # open notch
    kept = xyz[~hole & ~bay]
    new = fill_holes(kept, max_triangle_area_m2=1.0, grid_step_m=0.5)
    assert new.shape[1] == 3 and len(new) > 40
    nl = new[:, :2] - [X0, Y0]
    assert np.all((np.abs(nl[:, 0] - 15) < 2.6) & (np.abs(nl[:, 1] - 15) < 2.6))      # only in the hole
    assert np.allclose(new[:, 2], 30.0 + 0.2 * nl[:, 0], atol=1e-6)                  # on the roof plane
    # The fixed grid: nodes on multiples of the step.
    assert np.allclose(np.mod(new[:, :2] / 0.5 + 1e-9, 1.0), 0.0, atol=1e-6)
    assert len(fill_holes(kept, max_triangle_area_m2=1.0, max_edge_m=4.0)) == 0        # hole wider


def test_fill_holes_never_bridges_two_buildings():
    a, _ = roof(w=10, d=10, spacing=0.5, noise=0.0)
    b, _ = roof(w=10, d=10, spacing=0.5, noise=0.0, x0=13.0)      # 3.5 m apart
    both = np.concatenate([a, b])
    ids = np.r_[np.zeros(len(a), int), np.ones(len(b), int)]
    assert len(fill_holes(both, cluster_id=ids)) == 0
    new, new_ids = fill_holes(both, 1.0, cluster_id=ids, return_cluster_id=True)
    assert len(new) == len(new_ids) == 0
    assert fill_holes(np.zeros((0, 3))).shape == (0, 3)
    line = np.c_[np.arange(10.0), np.zeros(10), np.zeros(10)]
    assert fill_holes(line).shape == (0, 3)                       # collinear: nothing to fill


def test_a_wall_of_stacked_points_keeps_finite_heights_in_the_median_filter():
    # Facades seen by the cameras put more than max_neighbours points on one spot in plan: their own
    # height band fell out of the nearest neighbours and the median was NaN, which stopped the pipeline.
    from roofrecon.core.preparation.smoothing import median_filter_heights

    rng = np.random.default_rng(0)
    wall = np.column_stack([np.full(200, 5.0), np.full(200, 5.0), np.linspace(0.0, 20.0, 200)])  # one spot in plan
    roof = np.column_stack([rng.uniform(0, 10, (300, 2)), np.full(300, 20.0)])
    xyz = np.concatenate([wall, roof])
    out = median_filter_heights(xyz, 1.0, cluster_id=np.zeros(len(xyz), int), max_neighbours=32)
    assert np.isfinite(out).all()
    away = np.hypot(*(roof[:, :2] - 5.0).T) > 1.5          # roof points out of the wall's reach
    assert np.allclose(out[200:][away, 2], 20.0)
