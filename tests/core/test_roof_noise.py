"""Roof noise measured on the points, and RANSAC thresholds tightened for clean (lidar-like) clouds."""
from __future__ import annotations

import numpy as np

from roofrecon.core.primitives.parameters import RansacParameters
from roofrecon.core.primitives.noise_level import (MAX_THRESHOLD_FACTOR, MIN_THRESHOLD_FACTOR, WIDEN_NOISE_M,
                                                  dominant_plane_noise_m, parameters_for_cloud, roof_noise_m,
                                                  thresholds_for_noise)
from roofrecon.core.primitives.fitting import fit_roof_primitives


def _white_gable(known_roofs, noise_m, seed=0):
    xyz, _, _, _ = known_roofs.gable(seed=seed, noise_rms_m=0.0, density_per_m2=10.0, colour=False)
    xyz[:, 2] += np.random.default_rng(seed).normal(0.0, noise_m, len(xyz))
    return xyz


def test_dominant_plane_noise_finds_the_spread_of_one_face_not_of_the_roof(known_roofs):
    rng = np.random.default_rng(1)
    for sigma in (0.02, 0.1):
        noise = dominant_plane_noise_m(_white_gable(known_roofs, sigma), rng)
        assert 0.8 * sigma < noise < 1.25 * sigma, (sigma, noise)  # a 30-degree gable: two faces 3 m apart


def test_roof_noise_separates_lidar_from_satellite_noise(known_roofs):
    lidar = _white_gable(known_roofs, 0.02)
    satellite, _, _, _ = known_roofs.l_shape(seed=2, noise_rms_m=0.3)
    ids = np.zeros(len(lidar), np.int32)
    assert roof_noise_m(lidar, ids) < 0.03
    assert roof_noise_m(satellite, np.zeros(len(satellite), np.int32)) > 0.1
    assert np.isnan(roof_noise_m(lidar, np.full(len(lidar), -1)))  # no building


def test_thresholds_follow_the_noise_both_ways():
    base = RansacParameters()
    assert thresholds_for_noise(base, 0.1) is base and thresholds_for_noise(base, float("nan")) is base
    wavy = thresholds_for_noise(base, 1.5 * WIDEN_NOISE_M)  # a wide window and correlated noise
    assert np.isclose(wavy.distance_threshold_m, 1.5 * base.distance_threshold_m)
    assert np.isclose(wavy.max_plane_mse_m2, 1.5 ** 2 * base.max_plane_mse_m2)
    assert np.isclose(thresholds_for_noise(base, 10.0).distance_threshold_m,
                      MAX_THRESHOLD_FACTOR * base.distance_threshold_m)
    clean = thresholds_for_noise(base, 0.001)
    assert np.isclose(clean.distance_threshold_m, MIN_THRESHOLD_FACTOR * base.distance_threshold_m)
    assert np.isclose(clean.max_plane_mse_m2, MIN_THRESHOLD_FACTOR ** 2 * base.max_plane_mse_m2)
    middle = thresholds_for_noise(base, 0.03)
    assert clean.sigma_dis_m < middle.sigma_dis_m < base.sigma_dis_m
    assert middle.min_points == base.min_points and middle.iterations == base.iterations


def test_tightened_thresholds_model_a_raised_slab_a_lidar_roof_holds():
    """A flat 20 x 20 m roof with a 6 x 6 m slab 0.45 m higher (a plant deck) in 0.02 m noise: the
    satellite band (0.5 m) takes both as one plane, the measured one separates them."""
    rng = np.random.default_rng(4)
    xy = rng.random((6000, 2)) * 20.0
    slab = (np.abs(xy - 10.0) < 3.0).all(axis=1)
    xyz = np.c_[xy, 10.0 + 0.45 * slab + rng.normal(0, 0.02, len(xy))]
    ids, shape = np.zeros(len(xyz), np.int32), np.zeros(len(xyz), np.uint8)
    params, noise = parameters_for_cloud(RansacParameters(), xyz, ids, shape)
    assert noise < 0.03 and params.distance_threshold_m < 0.2
    pid, prims = fit_roof_primitives(xyz, ids, shape, params=params, seed=0)
    heights = {p.primitive_id: float(np.median(xyz[pid == p.primitive_id, 2])) for p in prims}
    slab_prim = np.bincount(pid[slab & (pid >= 0)]).argmax()
    assert abs(heights[slab_prim] - 10.45) < 0.05
    assert np.mean(pid[slab] == slab_prim) > 0.8 and np.mean(pid[~slab] == slab_prim) < 0.02
    pid_default, _ = fit_roof_primitives(xyz, ids, shape, seed=0)
    assert np.mean(pid_default[slab] == np.bincount(pid_default[~slab & (pid_default >= 0)]).argmax()) > 0.5


def test_patch_keys_number_patches_as_unique_rows():
    """The patches' numbering (which decides the fullest patches' order, hence the random draws)
    is np.unique's of the (building, cell) rows, negative cells and ids included."""
    from roofrecon.core.primitives.noise_level import lexicographic_keys

    rng = np.random.default_rng(5)
    rows = np.c_[rng.integers(-1, 40, 5000), rng.integers(-30, 30, (5000, 2))]
    _, expected, expected_counts = np.unique(rows, axis=0, return_inverse=True, return_counts=True)
    _, inverse, counts = np.unique(lexicographic_keys(rows), return_inverse=True, return_counts=True)
    assert np.array_equal(inverse.reshape(-1), expected.reshape(-1)) and np.array_equal(counts, expected_counts)
