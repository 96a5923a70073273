"""Roof synthesis (paper section 3.3): bending keeps the flat roof's noise; realistic vs standard."""
from __future__ import annotations

import hashlib
from dataclasses import replace

import numpy as np
import pytest
from scipy.spatial import cKDTree

from roofrecon.core.errors import RoofReconError
from roofrecon.core.roof_shape.synthesis import (
    CYLINDRICAL, DOMAIN_RANDOMISATION, SLOPED, SPHERICAL, RoofSynthesisSpec, bend_flat_roof, flat_roof_patches, randomised_noise_model,
    realistic_flat_patch, standard_flat_patch, stereo_on_composed_roof, synthesize_complex_roof,
    synthesize_simple_roof, synthesize_training_roofs)
from roofrecon.core.synthetic.noise_models import NoiseModel

MIN_RIDGE_ROUNDING_M = 0.1   # a 1.2-1.5 m matching window lowers a ridge by more than this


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


def _roofs_digest(roofs) -> str:
    """Checksum of roofs rounded to 0.1 mm (the last bits of numpy's float functions differ between
    versions; a changed range moves points by far more)."""
    h = hashlib.sha256()
    for xyz, rgb, labels in roofs:
        h.update(np.round(xyz, 4).astype(np.float64).tobytes())
        h.update(np.asarray(labels, np.uint8).tobytes())
        h.update(b"n" if rgb is None else np.round(rgb, 4).astype(np.float64).tobytes())
    return h.hexdigest()[:16]


def _three_kinds_of_roofs(spec=RoofSynthesisSpec()):
    rng = np.random.default_rng(21)
    patches = [realistic_flat_patch(14.0, 16.0, rng, clutter=False, spec=spec) for _ in range(2)]
    return (synthesize_training_roofs(6, seed=11, points_per_roof=256, spec=spec),
            synthesize_training_roofs(4, seed=12, source="standard", points_per_roof=256, spec=spec),
            synthesize_training_roofs(4, seed=13, flat_patches=patches, points_per_roof=256, spec=spec))


# Checksums of the roofs the synthesis gave before its ranges became RoofSynthesisSpec (commit
# 9b07c82): the shipped models were trained on these, so the default spec (domain randomisation off)
# must keep them.
SHIPPED_TRAINING_DIGESTS = ("cf05f1c1727a3704", "4a4f1544173a62c0", "b29b0367772f7175")


def test_the_default_spec_synthesizes_the_roofs_the_shipped_models_were_trained_on():
    realistic, standard, given = _three_kinds_of_roofs()
    assert [np.bincount(r[2], minlength=4).tolist() for r in standard] == \
        [[0, 256, 0, 0], [0, 123, 133, 0], [0, 256, 0, 0], [241, 0, 0, 15]]
    assert tuple(_roofs_digest(r) for r in (realistic, standard, given)) == SHIPPED_TRAINING_DIGESTS


def test_every_range_of_the_spec_reaches_the_roofs():
    default = [_roofs_digest(r) for r in _three_kinds_of_roofs()]
    steeper = [_roofs_digest(r) for r in _three_kinds_of_roofs(replace(RoofSynthesisSpec(), steep_pitch_deg=(20.0, 55.0)))]
    no_trees = [_roofs_digest(r) for r in _three_kinds_of_roofs(replace(RoofSynthesisSpec(), tree_share=0.0))]
    assert steeper != default and no_trees != default


def test_spec_is_plain_json():
    import json

    spec = RoofSynthesisSpec().as_dict()
    assert json.loads(json.dumps(spec)) == spec
    assert spec["steep_pitch_deg"] == [15.0, 50.0] and spec["low_pitch_share"] == 0.4


def _noise_free(spec: RoofSynthesisSpec, window_m: float) -> RoofSynthesisSpec:
    """Every roof seen by a stereo model with only a matching window of `window_m` (no height noise)."""
    return replace(spec, composed_stereo_share=1.0, matching_window_m=(window_m, window_m),
                   composed_white_noise_m=(0.0, 0.0), composed_correlated_noise_m=(0.0, 0.0),
                   smear_m=(0.0, 0.0), tree_share=0.0)


def test_matching_window_rounds_the_composed_roof_and_keeps_its_labels():
    # Issue 20: a gable ridge rounded by a matching window is still two planes. The window acts on the
    # composed roof (not on the flat patch before bending), and the labels stay those of the shapes.
    sharp_spec, round_spec = _noise_free(RoofSynthesisSpec(), 0.0), _noise_free(RoofSynthesisSpec(), 1.5)
    lowered = []
    for seed in range(12):
        xs, _, ls = synthesize_complex_roof(np.random.default_rng(seed), spec=sharp_spec)
        xr, _, lr = synthesize_complex_roof(np.random.default_rng(seed), spec=round_spec)
        np.testing.assert_array_equal(ls, lr)
        np.testing.assert_array_equal(xs[:, :2], xr[:, :2])
        if len(ls) and np.all(ls == SLOPED):
            lowered.append(xs[:, 2].max() - xr[:, 2].max())
    assert lowered and np.median(lowered) > MIN_RIDGE_ROUNDING_M


def test_stereo_on_composed_roof_rounds_a_ridge_and_keeps_planes_away_from_it():
    x, y = np.meshgrid(np.arange(-10, 10, 0.3), np.arange(-10, 10, 0.3))
    xyz = np.column_stack([x.ravel(), y.ravel(), 0.5 * (10 - np.abs(x.ravel()))])
    rounded = stereo_on_composed_roof(xyz, NoiseModel(white_noise_m=0.0, correlated_noise_m=0.0,
                                                      matching_window_m=1.2), np.random.default_rng(0))
    ridge, slope = np.abs(xyz[:, 0]) < 0.3, (np.abs(xyz[:, 0]) > 5) & (np.abs(xyz[:, 0]) < 7) & (np.abs(xyz[:, 1]) < 5)
    assert (xyz[ridge, 2] - rounded[ridge, 2]).mean() > MIN_RIDGE_ROUNDING_M
    assert np.abs(xyz[slope, 2] - rounded[slope, 2]).max() < 0.01


def test_domain_randomisation_never_draws_from_the_held_out_noise_models():
    # The held-out presets are how the robustness benchmark sees whether the method generalises: the
    # synthesis must not name them, and each must lie outside the ranges the spec draws from.
    import inspect

    from roofrecon.core.roof_shape import synthesis
    from roofrecon.core.synthetic.noise_models import HELD_OUT_PRESETS, PRESETS

    source = inspect.getsource(synthesis)
    for name in HELD_OUT_PRESETS + ("HELD_OUT_PRESETS", "PRESETS", "SPARSE_SHADOWED", "OBLIQUE_WALLS"):
        assert name not in source
    spec = RoofSynthesisSpec(**DOMAIN_RANDOMISATION)
    ranges = {"white_noise_m": spec.composed_white_noise_m, "correlated_noise_m": spec.composed_correlated_noise_m,
              "correlation_length_m": spec.composed_correlation_length_m, "matching_window_m": spec.matching_window_m,
              "density_per_m2": spec.density_per_m2, "void_fraction": spec.void_fraction}
    for name in HELD_OUT_PRESETS:
        held = PRESETS[name]
        outside = [f for f, (lo, hi) in ranges.items() if not lo <= getattr(held, f) <= hi]
        assert held.walls_seen or outside, name   # no drawn model sees walls
    drawn = [randomised_noise_model(np.random.default_rng(s), spec) for s in range(200)]
    assert not any(m.walls_seen for m in drawn)
    for f, (lo, hi) in ranges.items():
        values = np.array([getattr(m, f) for m in drawn])
        assert values.min() >= lo and values.max() <= hi
