"""Multi-cue hierarchical RANSAC: planes found on roofs with known planes and satellite-like noise."""
from __future__ import annotations

import numpy as np
import pytest

from roofrecon.core.errors import Canceled, RoofReconError
from roofrecon.core.primitives.hierarchical_ransac import hierarchical_ransac, median_height_pooling, point_pyramid
from roofrecon.core.primitives.multicue_ransac import fit_plane_svd, multicue_weights, score_hypotheses
from roofrecon.core.preparation.smoothing import median_filter_heights, moving_least_squares
from roofrecon.core.progress import Progress
from roofrecon.core.primitives.parameters import RansacParameters
from roofrecon.core.primitives.fitting import fit_roof_primitives
from roofrecon.core.evaluation.segmentation_quality import segmentation_quality
from roofrecon.core.synthetic.scene import generate_scene


OFFSET = np.array([500_000.0, 6_600_000.0, 40.0])  # real clouds sit at UTM offsets


def _angle_deg(a, b):
    return float(np.degrees(np.arccos(min(abs(float(np.dot(a, b))), 1.0))))


@pytest.mark.parametrize("roof", ["gable", "hip", "l_shape"])
def test_hierarchical_finds_the_true_planes(known_roofs, roof):
    xyz, rgb, truth, planes = getattr(known_roofs, roof)(seed=1, noise_rms_m=0.3)
    xyz = xyz + OFFSET
    pid, prims = fit_roof_primitives(xyz, np.zeros(len(xyz), int), np.ones(len(xyz), int), rgb, seed=1)
    q = segmentation_quality(truth, pid)
    assert q.completeness == 1.0 and q.correctness == 1.0, (roof, q)
    for t, f in q.matches:
        prim = prims[f]
        n_true, d_true = planes[t]
        # correlated noise tilts a face; the fit must be as close as a least-squares fit of its true points
        oracle, oracle_d = fit_plane_svd(xyz[truth == t] - OFFSET)
        assert _angle_deg(prim.params["normal"], n_true) < _angle_deg(oracle, n_true) + 1.5
        c0 = xyz[truth == t].mean(axis=0) - OFFSET
        true_z = -(n_true[:2] @ c0[:2] + d_true) / n_true[2]
        oracle_z = -(oracle[:2] @ c0[:2] + oracle_d) / oracle[2]
        # the fitted plane passes near the true plane at the face's centre
        fitted_z = prim.height_at((c0 + OFFSET)[None, :2])[0] - OFFSET[2]
        assert abs(fitted_z - true_z) < abs(oracle_z - true_z) + 0.2
        assert prim.params["normal"][2] > 0 and 0.1 < prim.rmse_m < 0.5
        assert abs(prim.slope_deg - 30.0) < 5.0 and prim.roof_shape == 1


def test_deterministic_for_a_seed_and_independent_of_other_buildings(known_roofs):
    xyz, rgb, _, _ = known_roofs.hip(seed=4)
    cid = np.zeros(len(xyz), int)
    a, pa = fit_roof_primitives(xyz, cid, np.ones(len(xyz)), rgb, seed=7)
    b, pb = fit_roof_primitives(xyz, cid, np.ones(len(xyz)), rgb, seed=7)
    assert np.array_equal(a, b) and [p.params["d"] for p in pa] == [p.params["d"] for p in pb]
    other, _, _, _ = known_roofs.gable(seed=5)
    both = np.concatenate([xyz, other + [100.0, 0.0, 0.0]])
    cid2 = np.r_[cid, np.ones(len(other), int)]
    c, _ = fit_roof_primitives(both, cid2, np.ones(len(both)), None if rgb is None else np.r_[rgb, rgb[:len(other)]],
                               seed=7)
    assert np.array_equal(c[:len(xyz)], a)  # seeded per building


def test_pyramid_keeps_the_median_height_point_per_cell():
    rng = np.random.default_rng(0)
    xyz = np.column_stack([rng.random((4000, 2)) * 20.0, rng.normal(5.0, 1.0, 4000)])
    keep, cell = median_height_pooling(xyz, 1.0)
    assert len(keep) == len(np.unique(cell)) <= 400
    for c in (0, 17, 123):
        z = np.sort(xyz[cell == c, 2])
        assert xyz[keep[c], 2] == z[(len(z) - 1) // 2]
    pyramid = point_pyramid(xyz, 3, 0.5)
    sizes = [len(level.index) for level in pyramid]
    assert sizes[0] == 4000 and sizes[0] > sizes[1] > sizes[2]
    # every level-l point's parent is a level-(l+1) point in the same 2^l x 0.5 m cell
    assert pyramid[1].parent.max() == sizes[2] - 1


def test_multicue_weights_follow_the_paper():
    params = RansacParameters(sigma_dis_m=0.5, sigma_nv=0.5, sigma_rgb=0.2)
    dist = np.array([[0.0], [0.5]])
    cos = np.array([[1.0], [np.cos(np.radians(60))]])
    c2 = np.array([[0.0], [0.04]])
    w = multicue_weights(dist, cos, c2, params)
    assert w[0, 0] == pytest.approx(1.0)
    expected = np.exp(-0.25 / 0.25) * np.exp(-(2 - 2 * 0.5) / 0.25) * np.exp(-0.04 / 0.04)
    assert w[1, 0] == pytest.approx(expected)
    assert multicue_weights(dist, np.array([[np.nan], [np.nan]]), None, params)[1, 0] == pytest.approx(np.exp(-1.0))


@pytest.mark.parametrize("with_normals,with_colour", [(True, True), (True, False), (False, True)])
def test_hypothesis_scores_are_the_sums_of_the_paper_weights_over_the_inliers(with_normals, with_colour):
    """The fused exponent of score_hypotheses is the product W = W_dis W_nv W_rgb, NaN normals weigh 1."""
    rng = np.random.default_rng(3)
    m, h = 500, 40
    xyz = rng.normal(size=(m, 3)) * [5.0, 5.0, 0.4]
    nrm = rng.normal(size=(m, 3)) + [0.0, 0.0, 3.0]
    nrm /= np.linalg.norm(nrm, axis=1)[:, None]
    nrm[::7] = np.nan
    rgb = rng.random((m, 3))
    hn = rng.normal(size=(h, 3)) + [0.0, 0.0, 4.0]
    hn /= np.linalg.norm(hn, axis=1)[:, None]
    hd = rng.normal(size=h) * 0.3
    hc = rng.random((h, 3))
    params = RansacParameters()
    n = nrm if with_normals else None
    c = rgb if with_colour else None
    s, counts = score_hypotheses(xyz.astype(np.float32), None if n is None else n.astype(np.float32),
                                 None if c is None else c.astype(np.float32), hn, hd, hc, params, True, 0.5)
    dist = np.abs(xyz @ hn.T + hd)
    w = multicue_weights(dist, None if n is None else n @ hn.T,
                         None if c is None else ((rgb[:, None, :] - hc[None]) ** 2).sum(axis=2), params)
    assert np.array_equal(counts, (dist < 0.5).sum(axis=0))
    np.testing.assert_allclose(s, np.where(dist < 0.5, w, 0.0).sum(axis=0), rtol=1e-4)
    plain, plain_counts = score_hypotheses(xyz.astype(np.float32), None, None, hn, hd, None, params, False, 0.5)
    assert np.array_equal(plain, plain_counts) and np.array_equal(plain, counts)

def test_hierarchical_is_at_least_as_good_as_plain_ransac(known_roofs):
    xyz, rgb, truth, _ = known_roofs.l_shape(seed=8, noise_rms_m=0.4)
    xyz = xyz - xyz.mean(axis=0)
    params = RansacParameters()
    hier = segmentation_quality(truth, hierarchical_ransac(xyz, rgb, None, params, 2).labels)
    plain = segmentation_quality(truth, hierarchical_ransac(xyz, None, None, params, 2, weighted=False,
                                                            levels=1).labels)
    assert hier.completeness >= plain.completeness and hier.correctness >= plain.correctness
    assert hier.completeness >= 0.75


def test_planes_spanning_separate_roofs_are_split(known_roofs):
    # two coplanar flat roofs 6 m apart in one cluster: two primitives, not one
    a, _, _, _ = known_roofs.gable_wings([(0.0, 0.0, 10.0, 10.0, 6.0, 0.0, False, False)], 6.0, 0.1, 0, False)
    b = a + [16.0, 0.0, 0.0]
    xyz = np.concatenate([a, b])
    pid, prims = fit_roof_primitives(xyz, np.zeros(len(xyz)), np.zeros(len(xyz)))
    assert len(prims) == 2
    assert len(np.unique(pid[:len(a)])) == 1 and pid[0] != pid[-1]
    assert all(p.roof_shape == 0 and p.slope_deg < 3.0 for p in prims)


def test_bad_input_gives_defined_results(known_roofs):
    rng = np.random.default_rng(1)
    params = RansacParameters(max_seconds_per_building=2.0)
    # few points, collinear points, NaN normals and coordinates, no planar points
    few = rng.random((10, 3))
    pid, prims = fit_roof_primitives(few, np.zeros(10), np.ones(10), params=params)
    assert (pid == -1).all() and prims == []
    line = np.column_stack([np.linspace(0, 10, 200), np.zeros(200), np.full(200, 5.0)])
    pid, prims = fit_roof_primitives(line, np.zeros(200), np.ones(200), params=params)
    assert prims == [] and (pid == -1).all()
    xyz, _, _, _ = known_roofs.gable(seed=2)
    normals = np.full((len(xyz), 3), np.nan)
    xyz_nan = xyz.copy()
    xyz_nan[:5] = np.nan
    pid, prims = fit_roof_primitives(xyz_nan, np.zeros(len(xyz)), np.ones(len(xyz)), normals=normals, params=params)
    assert len(prims) == 2 and (pid[:5] == -1).all()
    shapes = np.full(len(xyz), 255)
    pid, prims = fit_roof_primitives(xyz, np.zeros(len(xyz)), shapes)
    assert prims == [] and (pid == -1).all()
    pid, _ = fit_roof_primitives(xyz, np.full(len(xyz), -1), np.ones(len(xyz)))
    assert (pid == -1).all()
    with pytest.raises(RoofReconError):
        fit_roof_primitives(xyz, np.zeros(3), np.ones(len(xyz)))
    with pytest.raises(RoofReconError):
        fit_roof_primitives(xyz, np.zeros(len(xyz)), np.ones(len(xyz)), method="magic")


def test_time_cap_and_cancel_between_buildings(known_roofs):
    xyz, rgb, _, _ = known_roofs.hip(seed=6)
    params = RansacParameters(max_seconds_per_building=0.0)
    messages = []
    pid, prims = fit_roof_primitives(xyz, np.zeros(len(xyz)), np.ones(len(xyz)), rgb, params=params,
                                     progress=Progress(log=messages.append))
    assert len(prims) <= 1 and any("time limit" in m for m in messages)
    calls = []
    progress = Progress(report=calls.append, is_canceled=lambda: len(calls) >= 2)
    both = np.concatenate([xyz, xyz + [100.0, 0.0, 0.0], xyz + [200.0, 0.0, 0.0]])
    with pytest.raises(Canceled):
        fit_roof_primitives(both, np.repeat([0, 1, 2], len(xyz)), np.ones(len(both)), progress=progress)
    assert len(calls) == 2


def test_a_sloped_roof_taken_for_flat_still_gets_its_faces(known_roofs):
    # the roof shape classifier can be wrong: flat-labelled points the flat pass cannot explain
    # are fitted as sloped, and no horizontal slabs are cut through the faces
    xyz, rgb, truth, _ = known_roofs.hip(seed=1)
    pid, prims = fit_roof_primitives(xyz, np.zeros(len(xyz)), np.zeros(len(xyz)), rgb)
    q = segmentation_quality(truth, pid)
    assert q.completeness == 1.0 and q.correctness == 1.0
    assert all(p.roof_shape == 1 and p.slope_deg > 20.0 for p in prims)


def test_planes_found_on_synthetic_satellite_scenes():
    # scenes of the generator (0.4 m correlated noise, voids, smeared edges, small hips and gables),
    # smoothed as in the paper; seeds other than the benchmark's held-out 0-9
    found = n_true = correct = n_fitted = 0
    for seed in (106, 108):
        cloud = generate_scene(seed=seed, size_m=150.0).cloud
        bid = cloud.extra["truth_building_id"].astype(np.int64)
        shape = cloud.extra["truth_roof_shape"]
        face = cloud.extra["truth_plane_id"].astype(np.int64)
        roof = (bid >= 0) & (shape <= 3)
        xyz = cloud.xyz.copy()
        z = median_filter_heights(xyz[roof], cluster_id=bid[roof])
        xyz[roof] = moving_least_squares(z, cluster_id=bid[roof])
        pid, _ = fit_roof_primitives(xyz, bid, shape, cloud.rgb, seed=seed)
        q = segmentation_quality(np.where(roof & (face >= 0), bid * 1000 + face, -1), pid, min_true_points=30,
                                 ignore_unlabelled=True)
        found, n_true = found + q.found, n_true + q.n_true
        correct, n_fitted = correct + q.correct, n_fitted + q.n_fitted
    assert n_true >= 30
    assert found / n_true >= 0.93 and correct / n_fitted >= 0.93, (found, n_true, correct, n_fitted)


def test_small_hip_and_gable_roofs_get_all_their_faces(known_roofs):
    # 10 m x 6 m: hip ends of ~50 points whose normals differ from the long faces' by only ~35 deg
    found = n_true = correct = n_fitted = 0
    for seed in range(8):
        for hip in (True, False):
            xyz, rgb, truth, _ = known_roofs.gable_wings([(0.0, 0.0, 10.0, 6.0, 5.0, 25.0, hip, False)], 6.0, 0.3, seed)
            zeros, sloped = np.zeros(len(xyz), int), np.ones(len(xyz), int)
            pid, _ = fit_roof_primitives(xyz + OFFSET, zeros, sloped, rgb, seed=seed)
            q = segmentation_quality(truth, pid)
            found, n_true = found + q.found, n_true + q.n_true
            correct, n_fitted = correct + q.correct, n_fitted + q.n_fitted
    assert found / n_true >= 0.92 and correct / n_fitted >= 0.95, (found, n_true, correct, n_fitted)


def test_refit_of_all_planes_at_once_matches_per_plane_fits():
    from roofrecon.core.primitives.plane_cleanup import refit_all

    rng = np.random.default_rng(3)
    normals = np.array([[0.0, 0.5, 0.866], [0.0, 0.0, 1.0], [0.4, 0.0, 0.9165]])
    xy = rng.uniform(-10, 10, (3000, 2))
    labels = rng.integers(0, 3, 3000)
    z = -(normals[labels, 0] * xy[:, 0] + normals[labels, 1] * xy[:, 1] + 2.0 * labels) / normals[labels, 2]
    xyz = np.column_stack([xy, z + rng.normal(0, 0.1, 3000)])
    strip = (labels == 0) & (xy[:, 0] > 8.0)
    xyz[strip, 2] -= 1.5  # a drooping edge: tilts a least-squares fit, not the weighted one
    plain_n, plain_d = refit_all(xyz, labels)
    for k in range(3):
        n, d = fit_plane_svd(xyz[labels == k])
        assert np.abs(plain_n[k] - n).max() < 1e-9 and abs(plain_d[k] - d) < 1e-6
    robust_n, _ = refit_all(xyz, labels, None, RansacParameters())
    assert _angle_deg(robust_n[0], normals[0]) < 0.5 * _angle_deg(plain_n[0], normals[0])
    assert all(_angle_deg(robust_n[k], normals[k] / np.linalg.norm(normals[k])) < 1.0 for k in (1, 2))


def test_a_small_flat_roof_with_drooping_eaves_is_one_flat_plane():
    # the smoothing domes a small flat roof (eaves dragged down, unevenly): least squares on the
    # points near a level plane tilts it past the flat limit, yet it is one flat roof
    rng = np.random.default_rng(7)
    xy = rng.uniform([0.0, 0.0], [5.0, 6.0], (180, 2))
    dome = 0.06 * ((xy[:, 0] - 1.5) ** 2 + (xy[:, 1] - 3.0) ** 2)
    xyz = np.column_stack([xy, 10.0 - dome + rng.normal(0.0, 0.08, 180)]) + OFFSET
    pid, prims = fit_roof_primitives(xyz, np.zeros(180, int), np.zeros(180, int), seed=2)
    assert len(prims) == 1 and prims[0].roof_shape == 0 and (pid == 0).mean() > 0.8


def test_connected_component_check_of_all_planes_at_once_matches_plane_by_plane():
    from roofrecon.core.primitives.plane_cleanup import _split_disconnected_per_plane, split_disconnected

    rng = np.random.default_rng(5)
    for _ in range(30):
        n = int(rng.integers(5, 2000))
        xyz = rng.uniform(0.0, rng.uniform(3.0, 80.0), (n, 3))
        labels = np.where(rng.random(n) < 0.3, -1, rng.integers(0, int(rng.integers(1, 12)), n))
        gap, min_points = rng.uniform(0.3, 3.0), int(rng.integers(1, 40))
        out, source = split_disconnected(xyz, labels, gap, min_points)
        ref_out, ref_source = _split_disconnected_per_plane(xyz, labels, gap, min_points)
        assert (out == ref_out).all() and (source == ref_source).all()
    # two roofs 10 m apart on one plane are two planes
    xyz = np.concatenate([rng.uniform(0, 5, (100, 3)), rng.uniform(0, 5, (100, 3)) + [15.0, 0.0, 0.0]])
    out, source = split_disconnected(xyz, np.zeros(200, int), 1.0, 30)
    assert len(source) == 2 and (source == 0).all() and len(np.unique(out[:100])) == 1 and out[0] != out[150]


def test_a_face_the_smoothing_bent_is_merged_back_but_not_with_its_hip_neighbour():
    from roofrecon.core.primitives.plane_cleanup import merge_coplanar_planes, plan_neighbours

    # smoothing flattens a small face at its ridge and steepens it at its eave: RANSAC takes it for
    # two planes 18 deg apart falling the same way; the hip face beside it falls another way
    rng = np.random.default_rng(11)
    xy = rng.uniform([0.0, 0.0], [8.0, 6.0], (900, 2))
    hip = xy[:, 0] > 6.0
    upper = ~hip & (xy[:, 1] < 3.0)
    z = np.where(xy[:, 1] < 3.0, -np.tan(np.radians(14.0)) * xy[:, 1],
                 -np.tan(np.radians(14.0)) * 3.0 - np.tan(np.radians(32.0)) * (xy[:, 1] - 3.0))
    z = np.where(hip, z.min() + 1.0 - np.tan(np.radians(30.0)) * (xy[:, 0] - 6.0), z)
    xyz = np.column_stack([xy, z + rng.normal(0.0, 0.1, len(xy))])
    labels = np.where(hip, 2, np.where(upper, 0, 1))
    merged, levels = merge_coplanar_planes(xyz, labels, np.zeros(3, np.int64), RansacParameters(),
                                           plan_neighbours(xyz))
    assert len(levels) == 2
    assert len(np.unique(merged[~hip])) == 1 and not np.isin(merged[hip], merged[~hip]).any()


def test_pieces_of_one_face_fall_the_same_way_within_45_degrees_hip_faces_do_not():
    from roofrecon.core.primitives.plane_cleanup import same_fall

    def normal(slope_deg, azimuth_deg):
        s, a = np.radians(slope_deg), np.radians(azimuth_deg)
        return np.array([[np.sin(s) * np.sin(a), np.sin(s) * np.cos(a), np.cos(s)]])

    assert same_fall(normal(20, 0), normal(30, 40), 6.0)[0]       # a bent face's pieces (dev seeds: 34-45 deg)
    assert not same_fall(normal(20, 0), normal(30, 90), 6.0)[0]   # hip neighbours
    assert not same_fall(normal(20, 0), normal(20, 180), 6.0)[0]  # the two faces of a gable
    assert not same_fall(normal(3, 0), normal(30, 10), 6.0)[0]    # a flat roof has no fall


def _counting(monkeypatch, name):
    """Wrap a function of multicue_ransac so that its calls (and the hypotheses it draws) are counted."""
    from roofrecon.core.primitives import multicue_ransac

    calls = []
    inner = getattr(multicue_ransac, name)

    def counted(*args, **kwargs):
        calls.append(args[3] if name == "plane_hypotheses" else 1)
        return inner(*args, **kwargs)

    monkeypatch.setattr(multicue_ransac, name, counted)
    return calls


def test_a_search_without_a_large_enough_plane_stops_once_one_would_have_been_drawn(monkeypatch):
    from roofrecon.core.primitives.multicue_ransac import best_plane_hypothesis

    # scattered points hold no plane: the search runs to its cap unless it knows the smallest
    # plane it could accept (a third of the points), which it would have drawn within one batch
    xyz = np.random.default_rng(0).uniform([0, 0, 0], [20, 20, 40], (400, 3))
    params = RansacParameters()
    drawn = _counting(monkeypatch, "plane_hypotheses")
    best_plane_hypothesis(xyz, None, None, np.random.default_rng(1), params, False, 0.5, np.inf)
    capped = sum(drawn)
    drawn.clear()
    best_plane_hypothesis(xyz, None, None, np.random.default_rng(1), params, False, 0.5, np.inf,
                          min_inliers=len(xyz) // 3)
    assert capped == params.iterations and sum(drawn) == params.batch_size


def test_levels_below_the_top_give_up_at_their_first_rejected_candidate(monkeypatch):
    from roofrecon.core.primitives.multicue_ransac import extract_planes

    # every candidate on scattered points is rejected (its inliers are no 40-point roof)
    xyz = np.random.default_rng(0).uniform([0, 0, 0], [20, 20, 8], (300, 3))
    searches = _counting(monkeypatch, "best_plane_hypothesis")
    args = (xyz, None, None, np.ones(len(xyz), bool), RansacParameters(), np.random.default_rng(1), False,
            40, 0.12, 0.95, 1.5, np.inf, 60)
    assert extract_planes(*args) == [] and len(searches) == 3
    searches.clear()
    assert extract_planes(*args, max_failures=1) == [] and len(searches) == 1


def test_the_top_level_and_level_0_allow_three_rejected_candidates_a_level_between_one(monkeypatch):
    # scattered points hold no roof: every level's candidates are rejected
    xyz = np.random.default_rng(0).uniform([0, 0, 0], [40, 40, 200], (2000, 3))
    params = RansacParameters()
    searches = _counting(monkeypatch, "best_plane_hypothesis")
    for levels, expected in ((1, 3), (2, 6), (3, 7)):
        searches.clear()
        seg = hierarchical_ransac(xyz, None, None, params, seed=1, levels=levels)
        assert len(point_pyramid(xyz, levels, params.cell_size_m, params.min_level_points)) == levels
        assert len(seg.normals) == 0 and len(searches) == expected


def test_minimal_sets_are_a_seed_and_two_of_its_unfitted_neighbours():
    from roofrecon.core.primitives.multicue_ransac import neighbour_table, plane_hypotheses

    rng = np.random.default_rng(3)
    xyz = np.column_stack([rng.uniform(0, 10, (500, 2)), rng.normal(0, 0.1, 500)])
    table = neighbour_table(xyz, None, 8)
    fitted = rng.random(500) < 0.5
    table = np.where(fitted[np.maximum(table, 0)], -1, table)  # as extract_planes passes it
    _, _, sample, valid = plane_hypotheses(xyz, table, np.random.default_rng(4), 2000)
    assert valid.mean() > 0.5
    s = sample[valid]
    assert not fitted[s[:, 1:]].any() and (s[:, 1] != s[:, 0]).all() and (s[:, 2] != s[:, 1]).all()
    assert all(set(row[1:]) <= set(table[row[0]]) for row in s)
    lonely = (table[:, 1:] >= 0).sum(axis=1) < 2  # seeds left with fewer than two neighbours draw none
    assert not lonely[s[:, 0]].any() and lonely[sample[~valid, 0]].any()


def test_scores_are_the_full_matrix_column_sums_to_the_last_bit():
    """score_hypotheses weighs only the inliers; its scores must be the column sums of the whole
    (points x hypotheses) matrix of I * W, exactly (RANSAC picks the argmax: a last-bit change can
    change the plane), with normals (some missing) and colours."""
    rng = np.random.default_rng(4)
    n, params = 3000, RansacParameters()
    xyz = np.c_[rng.uniform(-15, 15, (n, 2)), rng.normal(0, 0.3, n)].astype(np.float32)
    nrm = rng.normal(0, 0.2, (n, 3))
    nrm[:, 2] = 1.0
    nrm = (nrm / np.linalg.norm(nrm, axis=1)[:, None]).astype(np.float32)
    nrm[::7] = np.nan
    rgb = rng.random((n, 3)).astype(np.float32)
    hn = rng.normal(0, 0.3, (40, 3))
    hn[:, 2] = 1.0
    hn /= np.linalg.norm(hn, axis=1)[:, None]
    hd, hc = rng.normal(0, 0.5, 40), rng.random((40, 3))
    dist = np.abs(xyz @ hn.T.astype(np.float32) + hd.astype(np.float32))
    cos = np.abs(np.where(np.isnan(nrm), np.float32(0), nrm) @ hn.T.astype(np.float32))
    nv = np.where(np.isnan(nrm).any(axis=1), np.float32(0), np.float32(2.0 / params.sigma_nv ** 2))[:, None]
    c2 = np.maximum(-2.0 * (rgb @ hc.T.astype(np.float32)) + np.sum(rgb * rgb, axis=1)[:, None]
                    + np.sum(hc.astype(np.float32) ** 2, axis=1)[None, :], 0.0)
    expo = (dist * dist * np.float32(1.0 / params.sigma_dis_m ** 2)
            + (np.minimum(cos, 1.0) * -np.float32(2.0 / params.sigma_nv ** 2) + nv)
            + c2 * np.float32(1.0 / params.sigma_rgb ** 2))
    expected = np.where(dist < params.distance_threshold_m, np.exp(-expo), np.float32(0)).sum(axis=0, dtype=np.float64)
    scores, counts = score_hypotheses(xyz, nrm, rgb, hn, hd, hc, params, True, params.distance_threshold_m)
    assert np.array_equal(counts, (dist < params.distance_threshold_m).sum(axis=0))
    assert np.array_equal(scores, expected)
