"""Building points, Euclidean clusters, derived building mask, the fit of a given mask to the
points (alignment, missed buildings, growth) and cluster footprints."""
from __future__ import annotations

import numpy as np
import pytest
from affine import Affine
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components
from scipy.spatial import cKDTree

from roofrecon.core.preparation import building_points as bp
from roofrecon.core.preparation import mask_refinement
from roofrecon.core.preparation.building_points import (building_points, cluster_footprints, derive_building_mask,
                                            euclidean_clusters)
from roofrecon.core.errors import Canceled, RoofReconError
from roofrecon.core.point_cloud import PointCloud
from roofrecon.core.progress import Progress
from roofrecon.core.raster import Raster

X0, Y0 = 600000.0, 5000000.0
UTM31 = "EPSG:32631"


def flat_dtm(z=50.0, size=100.0, cell=0.5, crs=UTM31):
    n = int(size / cell)
    return Raster(np.full((n, n), z, np.float32), Affine(cell, 0, X0, 0, -cell, Y0 + size), crs, -9999.0)


def box_points(x0, y0, w, d, z, spacing=0.5, noise=0.05, seed=0):
    gx, gy = np.meshgrid(np.arange(x0, x0 + w, spacing), np.arange(y0, y0 + d, spacing))
    rng = np.random.default_rng(seed)
    return np.c_[gx.ravel() + X0, gy.ravel() + Y0, z + rng.normal(0, noise, gx.size)]


def two_houses():
    ground = box_points(0, 0, 100, 100, 50.0, spacing=1.0)
    a = box_points(10, 10, 20, 15, 58.0)    # 8 m high
    b = box_points(60, 60, 25, 20, 56.0)    # 6 m high
    return np.concatenate([ground, a, b]), len(ground), len(a), len(b)


def mask_over(x0, y0, w, d, size=100.0, cell=0.5, crs=UTM31):
    n = int(size / cell)
    array = np.zeros((n, n), np.uint8)
    array[int((size - y0 - d) / cell):int((size - y0) / cell), int(x0 / cell):int((x0 + w) / cell)] = 1
    return Raster(array, Affine(cell, 0, X0, 0, -cell, Y0 + size), crs, None)


def test_points_in_mask_and_above_dtm():
    xyz, n_ground, n_a, n_b = two_houses()
    selected = building_points(xyz, flat_dtm(), mask_over(5, 5, 30, 25), 2.0, crs_wkt=UTM31)
    assert not selected[:n_ground].any()
    assert selected[n_ground:n_ground + n_a].all()
    assert not selected[n_ground + n_a:].any()           # house b is outside the mask
    everything = building_points(xyz, flat_dtm(), None, 2.0)
    assert everything[n_ground:].all() and not everything[:n_ground].any()
    assert not building_points(xyz, flat_dtm(), None, 7.0)[n_ground + n_a:].any()  # b is 6 m high


def test_mask_in_another_crs_or_elsewhere_is_refused():
    xyz, *_ = two_houses()
    with pytest.raises(RoofReconError, match="CRS"):
        building_points(xyz, flat_dtm(), mask_over(5, 5, 30, 25, crs="EPSG:4326"), crs_wkt=UTM31)
    far = mask_over(5, 5, 30, 25)
    far.transform = Affine(0.5, 0, X0 + 10000, 0, -0.5, Y0 + 100)
    with pytest.raises(RoofReconError, match="does not overlap"):
        building_points(xyz, flat_dtm(), far, crs_wkt=UTM31)


def test_no_points_above_dtm_gives_empty_result_and_warning():
    ground = box_points(0, 0, 50, 50, 50.0)
    messages = []
    selected = building_points(ground, flat_dtm(), mask_over(0, 0, 50, 50), progress=Progress(log=messages.append))
    assert selected.shape == (len(ground),) and not selected.any()
    assert messages and "no building points" in messages[0]


def brute_force_clusters(xyz, tolerance):
    pairs = cKDTree(xyz).query_pairs(tolerance, output_type="ndarray")
    n = len(xyz)
    graph = coo_matrix((np.ones(len(pairs)), (pairs[:, 0], pairs[:, 1])), shape=(n, n))
    return connected_components(graph, directed=False)[1]


def test_clusters_match_the_radius_graph_across_tiles(monkeypatch):
    monkeypatch.setattr(bp, "CLUSTER_TILE_POINTS", 300)  # many tiles on a small cloud
    rng = np.random.default_rng(3)
    xyz = np.c_[rng.uniform(0, 60, (3000, 2)), rng.uniform(0, 3, 3000)] + [X0, Y0, 0]
    labels = euclidean_clusters(xyz, tolerance_m=0.9, min_points=1, max_points=10**6)
    truth = brute_force_clusters(xyz, 0.9)
    assert labels.dtype == np.int32 and (labels >= 0).all()
    # Same partition: every truth component maps to exactly one label and back.
    pairs = np.unique(np.c_[labels, truth], axis=0)
    assert len(pairs) == len(np.unique(truth)) == len(np.unique(labels))
    sizes = np.bincount(labels)
    assert np.all(np.diff(sizes) <= 0)  # ids by decreasing size


def test_cluster_tolerance_and_size_limits():
    a = box_points(0, 0, 10, 10, 60.0)
    b = box_points(13, 0, 10, 10, 60.0)        # 3 m gap
    c = box_points(40, 40, 2, 2, 60.0)         # 16 points
    xyz = np.concatenate([a, b, c])
    labels = euclidean_clusters(xyz, 2.0, min_points=100)
    assert len(np.unique(labels[: len(a)])) == 1 and len(np.unique(labels[len(a):len(a) + len(b)])) == 1
    assert labels[0] != labels[len(a)]
    assert (labels[len(a) + len(b):] == -1).all()   # too small
    assert len(np.unique(euclidean_clusters(xyz, 4.0, min_points=100)[: len(a) + len(b)])) == 1
    assert (euclidean_clusters(xyz, 2.0, min_points=1, max_points=300) == -1).sum() == len(a) + len(b)
    duplicated = euclidean_clusters(np.concatenate([a, a]), 2.0)
    assert len(np.unique(duplicated)) == 1 and duplicated[0] == 0
    with pytest.raises(Canceled):
        euclidean_clusters(xyz, 2.0, progress=Progress(is_canceled=lambda: True))


def test_derived_mask_keeps_buildings_and_drops_trees():
    rng = np.random.default_rng(4)
    ground = box_points(0, 0, 100, 100, 50.0, spacing=0.7)
    house = box_points(20, 20, 20, 20, 58.0, spacing=0.4)
    tree_xy = rng.uniform(0, 12, (2500, 2)) + [65, 65]
    tree = np.c_[tree_xy + [X0, Y0], 50 + rng.uniform(3, 12, 2500)]       # a scattered crown
    wall = box_points(5, 80, 30, 0.6, 53.0, spacing=0.3)                   # a 3 m high thin wall
    xyz = np.concatenate([ground, house, tree, wall])
    rgb = np.full((len(xyz), 3), 0.5, np.float32)
    mask = derive_building_mask(PointCloud(xyz, rgb, crs_wkt=UTM31), flat_dtm())
    assert mask.array.dtype == np.uint8 and mask.crs_wkt == UTM31
    covered = mask.sample(xyz[:, :2], 0)
    n0, n1, n2 = len(ground), len(ground) + len(house), len(ground) + len(house) + len(tree)
    assert covered[n0:n1].mean() > 0.95
    assert covered[n1:n2].mean() < 0.05
    assert covered[n2:].mean() < 0.05
    assert mask.array.sum() * 0.25 == pytest.approx(400.0, rel=0.15)


def _uncoloured_without_mask(scene):
    """The scene's cloud without colour, its DTM as the pipeline makes it (cloth ground filter), and
    what extraction without a mask makes of it: (cloud, cluster_id)."""
    from roofrecon.core.preparation.extraction import extract_building_points
    from roofrecon.core.preparation.ground_filter import dtm_from_ground, ground_filter

    c = scene.cloud
    cloud = PointCloud(c.xyz, None, c.classification, c.synthetic, c.extra, c.crs_wkt)
    bounds = (*cloud.xyz[:, :2].min(axis=0), *cloud.xyz[:, :2].max(axis=0))
    dtm = dtm_from_ground(cloud.xyz[ground_filter(cloud.xyz)], bounds, 0.5, cloud.crs_wkt)
    return cloud, extract_building_points(cloud, dtm, None).cluster_id


@pytest.mark.parametrize("seed", [0, 4, 18], ids=["split-in-roof-mode", "crowns-attached", "split-below-median"])
def test_one_noisy_uncoloured_building_without_a_mask_stays_one_cluster(seed):
    """Issue 23 row 14: one building, 0.3 m noise, no colour, no mask. With no foliage Otsu's roof /
    foliage split (0.25 m) fell inside the roof's roughness mode (median 0.24 m) and the derived mask
    kept 62 % of the roof; the roof region's own upper tail keeps it whole. Seed 4: crowns attached
    (12 % of the region) widened the upper half of its roughness, 74.5 % kept; seed 18: the split
    (0.243 m) fell below the roof's median (0.251 m), 33.8 % kept. Height scatter tells their
    foliage-like points (seed 4: 95 % of the tree points, 24 % of the roof's) from the rest."""
    synthetic_scene = pytest.importorskip("roofrecon.core.synthetic.scene")
    scene = synthetic_scene.generate_scene(seed=seed, size_m=40.0, n_buildings=1, noise_rms_m=0.3)
    cloud, ids = _uncoloured_without_mask(scene)
    building = cloud.extra[synthetic_scene.TRUTH_BUILDING_ID] >= 0
    assert set(np.unique(ids[ids >= 0])) == {0}
    assert np.count_nonzero(ids[building] == 0) >= 0.95 * np.count_nonzero(building)


@pytest.mark.parametrize("scene_args", [
    dict(seed=2, size_m=80.0),                                          # three buildings among trees
    dict(seed=10, size_m=40.0, n_buildings=1, noise_rms_m=0.3),         # crowns attached to the roof
], ids=["foliage-rich", "crowns-attached"])
def test_roof_regions_admit_no_tree_otsus_split_keeps_out(monkeypatch, scene_args):
    """Without colour, a roof region raises its limit neither into the foliage the cloud shows (below
    its smoothest tenth: unbounded, 79 more tree points on the 80 m scene) nor when crowns widen the
    upper half of its roughness (ungated, 381 more on the 40 m one), and loses no building point."""
    synthetic_scene = pytest.importorskip("roofrecon.core.synthetic.scene")
    from roofrecon.core.point_cloud import CLASS_VEGETATION

    scene = synthetic_scene.generate_scene(**scene_args)
    cloud, ids = _uncoloured_without_mask(scene)
    monkeypatch.setattr(bp, "roof_region_floor", lambda dense, *_: np.zeros(dense.shape))
    _, otsu_ids = _uncoloured_without_mask(scene)
    tree = cloud.classification == CLASS_VEGETATION
    building = cloud.extra[synthetic_scene.TRUTH_BUILDING_ID] >= 0
    assert np.count_nonzero(tree) > 0.3 * np.count_nonzero(building)        # foliage enough to let in
    assert np.count_nonzero(tree & (ids >= 0)) <= np.count_nonzero(tree & (otsu_ids >= 0))
    assert np.count_nonzero(building & (ids >= 0)) >= np.count_nonzero(building & (otsu_ids >= 0))


def test_footprints_follow_an_l_shaped_building():
    part1 = box_points(0, 0, 30, 10, 60.0)
    part2 = box_points(0, 10, 10, 20, 60.0)
    xyz = np.concatenate([part1, part2])
    ids = np.zeros(len(xyz), np.int32)
    ids[:50] = -1
    out = cluster_footprints(xyz, ids, flat_dtm())
    assert len(out) == 1
    fp = out[0]
    assert fp["cluster_id"] == 0 and fp["n_points"] == len(xyz) - 50
    assert fp["polygon"].area == pytest.approx(500.0, rel=0.1)            # not the 900 m2 hull
    assert fp["median_height_m"] == pytest.approx(10.0, abs=0.1)
    assert cluster_footprints(xyz, np.full(len(xyz), -1)) == []


def test_synthetic_scene_with_truth_mask():
    synthetic_scene = pytest.importorskip("roofrecon.core.synthetic.scene")
    scene = synthetic_scene.generate_scene(seed=2, size_m=100.0)
    truth = scene.cloud.dimension("truth_building_id") >= 0 if "truth_building_id" in scene.cloud.extra else None
    selected = building_points(scene.cloud.xyz, scene.truth_dtm, scene.truth_mask, crs_wkt=scene.crs_wkt)
    tp = (selected & truth).sum()
    assert tp / selected.sum() > 0.9 and tp / truth.sum() > 0.9


def test_growth_beyond_a_shifted_mask_takes_the_roof_edge_but_not_the_tree_beside_it():
    rng = np.random.default_rng(4)
    roof = box_points(20, 20, 20, 20, 60.0, seed=4)                    # 20 x 20 m flat roof, 10 m high
    crown = np.column_stack([rng.uniform(X0 + 40.5, X0 + 44, 600), rng.uniform(Y0 + 25, Y0 + 35, 600),
                             57.0 + rng.normal(0, 1.2, 600)])          # a rough tree touching its east side
    xyz = np.concatenate([roof, crown])
    cloud = PointCloud(xyz)
    dtm = flat_dtm()
    mask = Raster(np.zeros((200, 200), np.uint8), dtm.transform, UTM31, None)
    mask.array[200 - 80:200 - 40, 36:76] = 1                           # the roof, shifted 2 m west
    selected = building_points(xyz, dtm, mask, crs_wkt=UTM31)
    ids = np.full(len(xyz), -1, np.int32)
    ids[selected] = euclidean_clusters(xyz[selected])
    height = bp.height_above_dtm(xyz, dtm)
    grown = bp.grow_beyond_mask(cloud, height, ids, max_m=2.0)
    is_roof = np.arange(len(xyz)) < len(roof)
    assert (ids[is_roof] >= 0).mean() < 0.92                             # the mask cut the east edge off
    assert (grown[is_roof] >= 0).mean() > 0.99 and set(grown[is_roof & (grown >= 0)]) == {0}
    assert (grown[~is_roof] >= 0).mean() < 0.1                           # the tree stays out
    np.testing.assert_array_equal(bp.grow_beyond_mask(cloud, height, ids, max_m=0.0), ids)


def test_growth_leaves_out_walls_and_ground_smeared_below_the_roof():
    roof = box_points(20, 20, 20, 20, 60.0, seed=5)                    # 10 m high flat roof
    ramp = box_points(40.1, 20, 1.5, 20, 0.0, spacing=0.25, seed=6)    # matching smears the wall down the side
    ramp[:, 2] += 59.5 - 3.4 * (ramp[:, 0] - X0 - 40.1)                 # 59.5 m at the eave to 54.4 m 1.5 m out
    xyz = np.concatenate([roof, ramp])
    ids = np.full(len(xyz), -1, np.int32)
    ids[:len(roof)] = 0
    height = bp.height_above_dtm(xyz, flat_dtm())
    # A roughness limit that lets the fold at the eave through: only the height test differs.
    without_test = bp.grow_beyond_mask(PointCloud(xyz), height, ids, max_roughness_m=0.5, max_drop_m=None)
    assert (without_test[len(roof):] >= 0).mean() > 0.9                # high and not green: it used to join
    grown = bp.grow_beyond_mask(PointCloud(xyz), height, ids, max_roughness_m=0.5)
    low = ramp[:, 2] < 58.0 - 0.2
    assert not (grown[len(roof):][low] >= 0).any()


def _houses_on_bare_ground():
    """two_houses without the ground points under the roofs (a surface model has one height per place)."""
    xyz, n_ground, n_a, n_b = two_houses()
    x, y = xyz[:n_ground, 0] - X0, xyz[:n_ground, 1] - Y0
    under = ((x >= 10) & (x < 30) & (y >= 10) & (y < 25)) | ((x >= 60) & (x < 85) & (y >= 60) & (y < 80))
    xyz = np.concatenate([xyz[:n_ground][~under], xyz[n_ground:]])
    xyz[:, :2] += 0.13  # off the cell edges, where a point's cell is a matter of rounding
    return xyz, int((~under).sum()), n_a, n_b


def test_a_shifted_mask_is_moved_back_onto_the_points():
    xyz, n_ground, n_a, n_b = _houses_on_bare_ground()
    dtm = flat_dtm()
    high = bp.height_above_dtm(xyz, dtm) >= 2.0
    mask = mask_over(10, 10, 20, 15)
    mask.array |= mask_over(60, 60, 25, 20).array
    moved = mask_refinement.shifted(mask, 1.5, -1.0)                    # the map's offset from the cloud
    dx, dy = mask_refinement.mask_offset_m(moved, xyz[:, :2], high)
    assert dx == pytest.approx(-1.5, abs=0.15) and dy == pytest.approx(1.0, abs=0.15)
    selected = building_points(xyz, dtm, mask_refinement.shifted(moved, dx, dy), crs_wkt=UTM31)
    assert selected[n_ground:].mean() > 0.98 and not selected[:n_ground].any()
    assert mask_refinement.mask_offset_m(mask, xyz[:, :2], high) == (0.0, 0.0)   # an aligned mask stays


def test_a_building_the_mask_misses_is_added_but_not_a_tree_or_an_edge():
    rng = np.random.default_rng(7)
    xyz, n_ground, n_a, n_b = _houses_on_bare_ground()                            # house a mapped, house b missed
    tree_xy = rng.uniform(0, 12, (2500, 2)) + [40, 70]
    tree = np.c_[tree_xy + [X0, Y0], 50 + rng.uniform(3, 12, 2500)]     # a rough crown the mask misses too
    annex = box_points(31, 10, 8, 8, 57.0, seed=8)                     # 1 m from house a: its edge, not a building
    xyz = np.concatenate([xyz, tree, annex])
    cloud = PointCloud(xyz, np.full((len(xyz), 3), 0.5, np.float32), crs_wkt=UTM31)
    dtm = flat_dtm()
    height = bp.height_above_dtm(xyz, dtm)
    selected = building_points(xyz, dtm, mask_over(10, 10, 20, 15), crs_wkt=UTM31)
    added = mask_refinement.missed_buildings(cloud, height, selected, derive_building_mask(cloud, dtm))
    a, b = slice(n_ground, n_ground + n_a), slice(n_ground + n_a, n_ground + n_a + n_b)
    assert added[b].mean() > 0.95
    assert not added[:n_ground].any() and not added[a].any()
    assert not added[n_ground + n_a + n_b:].any()                      # neither the tree nor the annex


def test_a_noisy_unmapped_roof_without_foliage_colour_is_added_but_not_a_greenish_one():
    """Stereo roofs vary in noise: an unmapped roof rougher than the mapped ones is still a building
    when none of its points is green, but not once a fifth of them are, and not when tree-rough."""
    added = {}
    for noise, green_share in ((0.14, 0.0), (0.14, 0.2), (0.6, 0.0)):
        xyz, n_ground, n_a, n_b = _houses_on_bare_ground()                        # house a mapped, b missed
        rng = np.random.default_rng(3)
        b = np.arange(n_ground + n_a, n_ground + n_a + n_b)
        xyz[b, 2] += rng.normal(0, noise, n_b)
        rgb = np.full((len(xyz), 3), 0.5, np.float32)
        rgb[b[rng.random(n_b) < green_share]] = [0.2, 0.6, 0.2]
        cloud = PointCloud(xyz, rgb, crs_wkt=UTM31)
        dtm = flat_dtm()
        selected = building_points(xyz, dtm, mask_over(10, 10, 20, 15), crs_wkt=UTM31)
        derived = derive_building_mask(cloud, dtm, max_roughness_m=1.0)  # the region exists; its test decides
        found = mask_refinement.missed_buildings(cloud, bp.height_above_dtm(xyz, dtm), selected, derived)
        added[(noise, green_share)] = found[b].mean()
    assert added[(0.14, 0.0)] > 0.95
    assert added[(0.14, 0.2)] < 0.05 and added[(0.6, 0.0)] < 0.05


def test_a_tree_crown_on_a_mapped_building_is_dropped_but_not_the_roof_or_a_green_roof():
    rng = np.random.default_rng(9)
    roof = box_points(20, 20, 20, 20, 60.0, seed=9)                    # a grey roof
    crown_xy = rng.uniform(0, 5, (400, 2)) + [36, 36]                  # a crown over its north-east corner
    crown = np.c_[crown_xy + [X0, Y0], 62.0 + rng.normal(0, 1.0, 400)]
    green_roof = box_points(60, 20, 15, 15, 58.0, seed=10)             # a smooth green roof elsewhere
    xyz = np.concatenate([roof, crown, green_roof])
    grey, green = np.array([0.5, 0.5, 0.5]), np.array([0.2, 0.6, 0.2])
    rgb = np.tile(grey, (len(xyz), 1))
    rgb[len(roof):] = green
    rgb[rng.choice(len(roof), len(roof) // 20, replace=False)] = green  # stereo colour noise on the roof
    cloud = PointCloud(xyz, rgb.astype(np.float32), crs_wkt=UTM31)
    ids = np.r_[np.zeros(len(roof) + len(crown), np.int32), np.ones(len(green_roof), np.int32)]
    crowns = mask_refinement.crowns_on_buildings(cloud, ids)
    is_crown = np.zeros(len(xyz), bool)
    is_crown[len(roof):len(roof) + len(crown)] = True
    assert crowns[is_crown].mean() > 0.9
    assert crowns[:len(roof)].mean() < 0.01                            # single green points stay
    assert not crowns[len(roof) + len(crown):].any()                   # a green roof is a building
    assert not mask_refinement.crowns_on_buildings(PointCloud(xyz), ids).any()  # no colour: no judgement


def test_the_stage_chain_aligns_the_mask_adds_the_missed_house_and_derives_a_mask_without_one():
    from roofrecon.core.preparation.extraction import extract_building_points

    xyz, n_ground, n_a, n_b = _houses_on_bare_ground()
    cloud = PointCloud(xyz, np.full((len(xyz), 3), 0.5, np.float32), crs_wkt=UTM31)
    mapped = mask_refinement.shifted(mask_over(10, 10, 20, 15), 1.0, 0.0)   # house b unmapped, map offset 1 m
    found = extract_building_points(cloud, flat_dtm(), mapped)
    assert found.mask_shift_m[0] == pytest.approx(-1.0, abs=0.15) and found.derived_mask is None
    assert found.added_points > 0.95 * n_b
    ids = found.cluster_id
    assert not found.selected[:n_ground].any() and set(np.unique(ids[n_ground:])) == {0, 1}
    alone = extract_building_points(cloud, flat_dtm(), None)
    assert alone.derived_mask is not None and alone.mask_shift_m == (0.0, 0.0)
    np.testing.assert_array_equal(alone.cluster_id >= 0, ids >= 0)


def test_local_roughness_is_the_root_of_the_smallest_covariance_eigenvalue():
    from roofrecon.core.neighbourhood import local_covariance, local_roughness

    rng = np.random.default_rng(11)
    xyz = np.c_[rng.random((3000, 2)) * 30 + [X0, Y0], 55.0 + rng.normal(0, 0.1, 3000)]
    xyz[:1000, 2] += rng.uniform(0, 6, 1000)                            # a rough (tree-like) third
    evals, _ = local_covariance(xyz, 24)
    rough = local_roughness(xyz, 24)
    assert np.allclose(rough, np.sqrt(np.maximum(evals[:, 0], 0.0)), rtol=1e-9, atol=1e-9)
    assert np.median(rough[:1000]) > 3 * np.median(rough[1000:])


def test_height_scatter_sees_the_vertical_noise_a_3d_neighbourhood_hides():
    """Foliage's 0.7 m of matching noise reads about half in 3D roughness (its nearest points in 3D
    are those at similar heights); in plan, about a sloped plane, it reads whole."""
    from roofrecon.core.neighbourhood import height_scatter, local_roughness

    rng = np.random.default_rng(3)
    xy = rng.random((6000, 2)) * [40, 25]                                   # 6 points per m2
    sigma = np.where(xy[:, 0] < 20, 0.25, 0.75)                               # a roof, then foliage
    xyz = np.c_[xy + [X0, Y0], 60.0 + 0.5 * xy[:, 1] + rng.normal(0, 1, len(xy)) * sigma]
    inner = (np.abs(xy[:, 0] - 20) > 3) & (xy[:, 1] > 3) & (xy[:, 1] < 22)
    roof, leaves = inner & (xy[:, 0] < 20), inner & (xy[:, 0] > 20)
    scatter, rough = height_scatter(xyz, 24), local_roughness(xyz, 24)
    assert np.median(scatter[roof]) == pytest.approx(0.25, rel=0.15)
    assert np.median(scatter[leaves]) == pytest.approx(0.75, rel=0.15)
    assert np.median(rough[leaves]) < 0.6 * 0.75                                  # what 3D neighbours hide
    contrast = [np.median(v[leaves]) / np.median(v[roof]) for v in (scatter, rough)]
    assert contrast[0] > 1.3 * contrast[1]
    assert np.all(height_scatter(xyz[:2], 24) == 0.0)
