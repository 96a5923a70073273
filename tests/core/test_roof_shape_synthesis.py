"""Roof synthesis (paper section 3.3): bending keeps the flat roof's noise; realistic vs standard."""
from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial import cKDTree

from roofrecon.core.errors import RoofReconError
from roofrecon.core.roof_shape.synthesis import (
    CYLINDRICAL, SPHERICAL, bend_flat_roof, flat_roof_patches, realistic_flat_patch, standard_flat_patch,
    synthesize_simple_roof, synthesize_training_roofs)


def _noisy_flat(rng, n=3000, half=10.0):
    xy = rng.uniform(-half, half, (n, 2))
    return np.column_stack([xy, 12.0 + rng.normal(0, 0.3, n)])


def test_bending_moves_each_point_by_the_shape_and_keeps_its_noise():
    rng = np.random.default_rng(1)
    flat = _noisy_flat(rng)
    radius = 12.0
    dome = lambda xy: np.sqrt(np.maximum(radius ** 2 - (xy ** 2).sum(1), 0))
    bent = bend_flat_roof(flat, dome)
    np.testing.assert_allclose(bent[:, :2], flat[:, :2])
    noise_before = flat[:, 2] - flat[:, 2].mean()
    noise_after = bent[:, 2] - dome(bent[:, :2])
    np.testing.assert_allclose(noise_after, noise_before, atol=1e-9)


def test_synthesized_cylinder_and_sphere_rise_towards_their_axis_or_centre():
    rng = np.random.default_rng(3)
    for label in (CYLINDRICAL, SPHERICAL):
        roof = synthesize_simple_roof(label, rng, "standard")
        xy, z = roof.xyz[:, :2], roof.xyz[:, 2]
        across = np.abs(xy[:, 0]) if label == CYLINDRICAL else np.hypot(xy[:, 0], xy[:, 1])
        inner, outer = across < np.quantile(across, 0.2), across > np.quantile(across, 0.8)
        assert z[inner].mean() > z[outer].mean() + 0.5


def test_realistic_patches_carry_correlated_noise_and_standard_ones_white_noise():
    rng = np.random.default_rng(5)

    def neighbour_correlation(xyz):
        z = xyz[:, 2] - np.median(xyz[:, 2])
        core = np.abs(z) < 1.0   # leave out clutter and the smeared rim
        pts, z = xyz[core], z[core]
        _, nn = cKDTree(pts[:, :2]).query(pts[:, :2], k=2)
        return np.corrcoef(z, z[nn[:, 1]])[0, 1]

    real = [neighbour_correlation(realistic_flat_patch(12, 15, rng, clutter=False)[0]) for _ in range(4)]
    std = [neighbour_correlation(standard_flat_patch(12, 15, rng)[0]) for _ in range(4)]
    assert np.mean(real) > 0.3
    assert abs(np.mean(std)) < 0.1


def test_training_roofs_are_seeded_bounded_and_cover_all_shapes():
    a = synthesize_training_roofs(30, seed=7, points_per_roof=512)
    b = synthesize_training_roofs(30, seed=7, points_per_roof=512)
    c = synthesize_training_roofs(30, seed=8, points_per_roof=512)
    assert len(a) == 30
    for (xa, _, la), (xb, _, lb) in zip(a, b):
        np.testing.assert_array_equal(xa, xb)
        np.testing.assert_array_equal(la, lb)
    assert not np.array_equal(a[0][0], c[0][0])
    assert max(len(x) for x, _, _ in a) <= 512
    labels = np.concatenate([lab for _, _, lab in a])
    assert set(np.unique(labels)) == {0, 1, 2, 3}
    assert any(len(np.unique(lab)) > 1 for _, _, lab in a)  # complex roofs mix shapes


def test_given_flat_patches_are_used_and_flat_buildings_found():
    rng = np.random.default_rng(2)
    flat = _noisy_flat(rng, 4000, 20.0)
    sloped = flat.copy()
    sloped[:, 2] += 0.5 * sloped[:, 0]
    xyz = np.concatenate([flat, sloped + [100, 0, 0]])
    bid = np.repeat([0, 1], len(flat)).astype(np.int32)
    shape = np.repeat([0, 1], len(flat)).astype(np.uint8)
    patches = flat_roof_patches(xyz, None, bid, shape)
    assert len(patches) == 1 and len(patches[0][0]) == len(flat)
    roofs = synthesize_training_roofs(8, seed=1, flat_patches=patches, points_per_roof=800)
    assert len(roofs) == 8


def test_unknown_source_is_refused():
    with pytest.raises(RoofReconError):
        synthesize_training_roofs(2, seed=0, source="ideal")
