"""Region growing on normals (the PCL-style baseline): loose thresholds merge, strict ones split."""
from __future__ import annotations

import numpy as np

from roofrecon.core.primitives.region_growing import LOOSE, STRICT, RegionGrowingThresholds, region_growing
from roofrecon.core.primitives.fitting import fit_roof_primitives
from roofrecon.core.evaluation.segmentation_quality import segmentation_quality


def test_clean_gable_gives_its_two_faces(known_roofs):
    xyz, _, truth, _ = known_roofs.gable(seed=0, noise_rms_m=0.02)
    labels = region_growing(xyz, RegionGrowingThresholds(angle_deg=10.0, curvature=0.02))
    q = segmentation_quality(truth, labels)
    assert q.completeness == 1.0 and q.correctness == 1.0


def test_loose_under_segments_and_strict_over_segments_noisy_roofs(known_roofs):
    xyz, _, truth, _ = known_roofs.hip(seed=1, noise_rms_m=0.3)
    loose = segmentation_quality(truth, region_growing(xyz, LOOSE))
    strict = segmentation_quality(truth, region_growing(xyz, STRICT))
    assert loose.n_fitted < 4 and loose.under_segmented >= 1
    assert strict.completeness < 1.0 or strict.correctness < 1.0


def test_small_regions_are_dropped_and_results_repeat(known_roofs):
    rng = np.random.default_rng(0)
    noise = rng.normal(size=(300, 3)) * 5.0
    labels = region_growing(noise, STRICT, min_points=30)
    assert np.all(np.bincount(labels[labels >= 0]) >= 30) if (labels >= 0).any() else True
    xyz, _, _, _ = known_roofs.l_shape(seed=2)
    a = region_growing(xyz, LOOSE)
    assert np.array_equal(a, region_growing(xyz, LOOSE))


def test_region_growing_methods_through_fit_roof_primitives(known_roofs):
    xyz, _, truth, _ = known_roofs.gable(seed=3, noise_rms_m=0.05)
    for method in ("region_growing", "region_growing_strict"):
        pid, prims = fit_roof_primitives(xyz, np.zeros(len(xyz)), np.ones(len(xyz)), method=method)
        assert len(prims) >= 1 and all(p.kind == "plane" and p.level == 0 for p in prims)
        assert set(np.unique(pid[pid >= 0])) == {p.primitive_id for p in prims}
