"""Segmenting clusters with the shipped roof shape model: coverage, bad clusters, accuracy."""
from __future__ import annotations

import numpy as np
import pytest

pytest.importorskip("torch")

from roofrecon.core.evaluation.metrics import roof_shape_accuracy  # noqa: E402
from roofrecon.core.progress import Progress  # noqa: E402
from roofrecon.core.roof_shape import load_roof_shape_model, segment_roof_shapes  # noqa: E402
from roofrecon.core.roof_shape.inference import cluster_tiles  # noqa: E402


@pytest.fixture(scope="module")
def model():
    return load_roof_shape_model()


@pytest.fixture(scope="module")
def scene():
    synthetic_scene = pytest.importorskip("roofrecon.core.synthetic.scene")
    scene = synthetic_scene.generate_scene(seed=0, size_m=200.0)   # seed 0: never trained on
    cloud = scene.cloud
    curved = [b.building_id for b in scene.buildings if b.roof_kind in ("vault", "dome")]
    return cloud.xyz, cloud.rgb, cloud.extra["truth_building_id"], cloud.extra["truth_roof_shape"], curved


def test_held_out_scene_is_segmented_accurately_with_and_without_colour(model, scene):
    xyz, rgb, bid, truth, curved = scene
    assert len(curved) >= 2
    for colour in (rgb, None):
        shape, prob = segment_roof_shapes(xyz, bid, colour, model=model)
        inside = bid >= 0
        assert np.all(shape[inside] <= 3) and np.all(shape[~inside] == 255)
        assert np.all((prob[inside] >= 0.25) & (prob[inside] <= 1.0))
        accuracy, _, _ = roof_shape_accuracy(truth[inside], shape[inside])
        assert accuracy > 0.9
        for b in curved:  # every vault and dome recognised as curved
            on_curve = (bid == b) & (truth >= 2) & (truth <= 3)
            assert np.isin(shape[on_curve], (2, 3)).mean() > 0.5


def test_labels_hardly_change_when_the_scene_is_rotated(model, scene):
    xyz, rgb, bid, _, _ = scene
    a, _ = segment_roof_shapes(xyz, bid, rgb, model=model)
    angle = np.radians(37.0)
    rot = np.array([[np.cos(angle), -np.sin(angle), 0], [np.sin(angle), np.cos(angle), 0], [0, 0, 1]])
    b, _ = segment_roof_shapes(xyz @ rot.T, bid, rgb, model=model)
    inside = bid >= 0
    # Trained with rotation augmentation, not invariant by construction: 0.997 with the shipped weights.
    assert np.mean(a[inside] == b[inside]) > 0.8


def test_tiny_and_degenerate_clusters_get_no_shape_and_a_warning(model):
    rng = np.random.default_rng(0)
    roof = np.column_stack([rng.uniform(0, 20, (800, 2)), 10 + rng.normal(0, 0.2, 800)])
    tiny = rng.uniform(100, 101, (6, 3))
    line = np.column_stack([np.linspace(200, 230, 200), np.full(200, 50.0), np.full(200, 8.0)])
    wall = np.column_stack([np.linspace(300, 320, 300), np.full(300, 5.0), rng.uniform(0, 10, 300)])
    xyz = np.concatenate([roof, tiny, line, wall])
    cid = np.repeat([0, 1, 2, 3], [800, 6, 200, 300]).astype(np.int32)
    messages = []
    shape, prob = segment_roof_shapes(xyz, cid, None, model=model, progress=Progress(log=messages.append))
    assert np.all(shape[:800] <= 3) and np.mean(shape[:800] == 0) > 0.9   # a noisy flat roof is flat
    assert np.all(shape[800:] == 255) and np.all(prob[800:] == 0)
    assert len(messages) == 3 and all("no roof shape" in m for m in messages)


def test_large_clusters_are_covered_by_overlapping_tiles_of_the_budget():
    rng = np.random.default_rng(1)
    xy = rng.uniform(0, 150, (60_000, 2))
    tiles = cluster_tiles(xy, 1024)
    counts = np.bincount(np.concatenate(tiles), minlength=len(xy))
    assert counts.min() >= 1                      # every point labelled
    assert 1.2 < counts.mean() < 1.8              # overlapping, but not wastefully
    assert all(len(t) == 1024 for t in tiles)
    assert cluster_tiles(xy[:900], 1024)[0].tolist() == list(range(900))  # small: one sample


def test_same_seed_same_labels_and_bad_lengths_refused(model):
    from roofrecon.core.errors import RoofReconError

    rng = np.random.default_rng(2)
    xyz = np.column_stack([rng.uniform(0, 60, (5000, 2)), rng.normal(0, 0.3, 5000)])
    xyz[:, 2] += 0.4 * np.abs(xyz[:, 0] - 30)
    cid = np.zeros(5000, np.int32)
    a = segment_roof_shapes(xyz, cid, model=model, seed=3)
    b = segment_roof_shapes(xyz, cid, model=model, seed=3)
    np.testing.assert_array_equal(a[0], b[0])
    # Clusters spread over threads: the same labels and probabilities as on one.
    several = np.concatenate([xyz + [100.0 * k, 0, 0] for k in range(3)])
    ids = np.repeat(np.arange(3, dtype=np.int32), len(xyz))
    one = segment_roof_shapes(several, ids, model=model, threads=1)
    two = segment_roof_shapes(several, ids, model=model, threads=2)
    np.testing.assert_array_equal(one[0], two[0])
    np.testing.assert_array_equal(one[1], two[1])
    np.testing.assert_array_equal(one[0][:5000], a[0])
    assert np.mean(a[0] == 1) > 0.8   # a 22-degree gable is sloped
    with pytest.raises(RoofReconError):
        segment_roof_shapes(xyz, cid[:10], model=model)


def test_four_views_make_the_labels_invariant_to_quarter_turns(model):
    synthetic_scene = pytest.importorskip("roofrecon.core.synthetic.scene")
    cloud = synthetic_scene.generate_scene(seed=3, size_m=150.0).cloud
    xyz, rgb, bid = cloud.xyz, cloud.rgb, cloud.extra["truth_building_id"]
    quarter = xyz[:, [1, 0, 2]] * [-1.0, 1.0, 1.0]   # turned by 90 deg about z
    inside = bid >= 0
    one = [segment_roof_shapes(p, bid, rgb, model=model)[0][inside] for p in (xyz, quarter)]
    four = [segment_roof_shapes(p, bid, rgb, model=model, views=4)[0][inside] for p in (xyz, quarter)]
    # one view: the network is not rotation invariant (0.86 of the labels agree on this scene); the
    # turned cloud's four views are the original's, so the labels are the same
    assert np.mean(one[0] == one[1]) < 0.95
    assert np.mean(four[0] == four[1]) > 0.999
