"""The synthetic satellite scene and the satellite-like degradation of real lidar."""
from __future__ import annotations

import json

import numpy as np
import pytest

from roofrecon.core.point_cloud import CLASS_BUILDING, CLASS_GROUND, CLASS_VEGETATION, PointCloud
from roofrecon.core.primitives.types import RoofPrimitive
from roofrecon.core.synthetic.satellite_noise import degrade_to_satellite
from roofrecon.core.synthetic.buildings import ROOF_KINDS
from roofrecon.core.synthetic.scene import generate_scene, write_scene


@pytest.fixture(scope="module")
def scene():
    return generate_scene(seed=3, size_m=100.0, n_buildings=7)


@pytest.fixture(scope="module")
def clean_scene():
    """No height noise: geometry checks can be tight."""
    return generate_scene(seed=3, size_m=100.0, n_buildings=7, noise_rms_m=0.0)


def test_same_seed_same_scene_other_seed_differs(scene):
    again = generate_scene(seed=3, size_m=100.0, n_buildings=7)
    np.testing.assert_array_equal(scene.cloud.xyz, again.cloud.xyz)
    np.testing.assert_array_equal(scene.cloud.rgb, again.cloud.rgb)
    np.testing.assert_array_equal(scene.building_mask.array, again.building_mask.array)
    for name in scene.cloud.extra:
        np.testing.assert_array_equal(scene.cloud.extra[name], again.cloud.extra[name])
    other = generate_scene(seed=4, size_m=100.0, n_buildings=7)
    assert len(other.cloud) != len(scene.cloud) or not np.array_equal(other.cloud.xyz, scene.cloud.xyz)
    assert not np.array_equal(other.truth_mask.array, scene.truth_mask.array)


def test_default_layout_has_every_roof_kind_without_overlaps():
    from roofrecon.core.synthetic.layout import make_layout

    layout = make_layout(300.0, int(round(300.0 ** 2 / 2200.0)), np.random.default_rng(0))
    assert {b.roof_kind for b in layout.buildings} == set(ROOF_KINDS)
    fps = layout.local_footprints
    for i in range(len(fps)):
        for j in range(i + 1, len(fps)):
            assert fps[i].intersection(fps[j]).area < 1e-6, (i, j)
    heights = [b.top_z_m - b.ground_z_m for b in layout.buildings]
    assert min(heights) >= 3.0 and max(heights) > 30.0
    areas = [fp.area for fp in fps]
    assert min(areas) < 40.0 and max(areas) > 500.0


def test_cloud_has_colour_classes_truth_dims_and_crs(scene):
    c = scene.cloud
    assert c.crs_wkt and "32611" in c.crs_wkt
    assert c.rgb.dtype == np.float32 and 0.0 <= c.rgb.min() and c.rgb.max() <= 1.0
    assert {CLASS_GROUND, CLASS_BUILDING, CLASS_VEGETATION} <= set(np.unique(c.classification))
    assert c.extra["truth_building_id"].dtype == np.int32
    assert c.extra["truth_roof_shape"].dtype == np.uint8
    assert c.extra["truth_plane_id"].dtype == np.int32
    bid = c.extra["truth_building_id"]
    np.testing.assert_array_equal(bid >= 0, c.classification == CLASS_BUILDING)
    assert np.all(c.extra["truth_roof_shape"][bid < 0] == 255)
    assert c.xyz[:, 0].min() > 478000.0 and c.xyz[:, 1].min() > 3638000.0
    density = len(c) / 100.0 ** 2
    assert 5.0 < density < 7.0


def test_truth_labels_match_faces(clean_scene):
    c = clean_scene.cloud
    pid = c.extra["truth_plane_id"]
    shape = c.extra["truth_roof_shape"]
    bid = c.extra["truth_building_id"]
    seen_shapes, close = set(), []
    for b in clean_scene.buildings:
        assert set(b.roof_shapes) == {f["roof_shape"] for f in b.faces}
        for f in b.faces:
            on = pid == f["plane_id"]
            if on.sum() < 30:
                continue
            assert np.all(shape[on] == f["roof_shape"]) and np.all(bid[on] == b.building_id)
            prim = RoofPrimitive(f["plane_id"], b.building_id, f["kind"], f["roof_shape"], f["params"], 0, 0.0)
            residual = np.abs(c.xyz[on, 2] - prim.height_at(c.xyz[on, :2]))
            # Edge smearing moves a rim of points; the rest of the face lies on it exactly.
            assert np.median(residual) < 0.5, (b.roof_kind, f["kind"])
            close.append(residual < 0.3)
            inside = np.mean([f["polygon"].buffer(0.3).contains(_pt(p)) for p in c.xyz[on][::7, :2]])
            assert inside > 0.95
            seen_shapes.add(f["roof_shape"])
    assert np.concatenate(close).mean() > 0.7
    assert seen_shapes == {0, 1, 2, 3}


def _pt(xy):
    from shapely.geometry import Point
    return Point(float(xy[0]), float(xy[1]))


def test_noise_is_spatially_correlated_with_the_requested_rms(scene, clean_scene):
    # same seed: the same layout, only heights differ (voids too, but the grid is shared)
    a, b = scene.cloud, clean_scene.cloud
    assert len(a) == len(b)
    dz = a.xyz[:, 2] - b.xyz[:, 2]
    ground = (a.classification == CLASS_GROUND)
    # without the blunders (mismatched points) in the tail
    ground &= np.abs(dz) < np.quantile(np.abs(dz[ground]), 0.99)
    assert 0.3 < dz[ground].std() < 0.5
    from scipy.spatial import cKDTree
    xy = a.xyz[ground, :2]
    _, nn = cKDTree(xy).query(xy, k=2)
    near = np.corrcoef(dz[ground], dz[ground][nn[:, 1]])[0, 1]
    far = np.corrcoef(dz[ground], np.roll(dz[ground], len(xy) // 2))[0, 1]
    assert near > 0.15 and abs(far) < 0.05


def test_truth_rasters_aligned_with_crs(scene):
    grids = [scene.building_mask, scene.truth_mask, scene.truth_dsm, scene.truth_dtm]
    for r in grids:
        assert r.transform == scene.truth_dsm.transform and r.shape == scene.truth_dsm.shape
        assert r.crs_wkt and "32611" in r.crs_wkt
        assert r.cell_size == 0.5
    assert scene.truth_dsm.array.dtype == np.float32 and scene.truth_dtm.array.dtype == np.float32
    height = scene.truth_dsm.array - scene.truth_dtm.array
    inside = scene.truth_mask.array == 1
    assert height[inside].min() > 2.0 and np.abs(height[~inside]).max() < 1e-3
    # the points' building ids agree with the truth mask under them
    c = scene.cloud
    under = scene.truth_mask.sample(c.xyz[:, :2], outside=0)
    agree = (under == 1) == (c.extra["truth_building_id"] >= 0)
    tree = c.classification == CLASS_VEGETATION
    assert agree[~tree].mean() > 0.97


@pytest.fixture(scope="module")
def default_scene():
    return generate_scene(seed=0)


def test_default_scene_has_every_roof_kind_and_target_density(default_scene):
    assert {b.roof_kind for b in default_scene.buildings} == set(ROOF_KINDS)
    assert abs(len(default_scene.cloud) / 300.0 ** 2 - 6.0) < 0.5
    assert set(np.unique(default_scene.cloud.extra["truth_roof_shape"])) == {0, 1, 2, 3, 255}


def test_input_mask_has_realistic_errors(default_scene):
    scene = default_scene
    m, t = scene.building_mask.array == 1, scene.truth_mask.array == 1
    iou = (m & t).sum() / (m | t).sum()
    assert 0.7 < iou < 0.97
    missed = scene.mask_errors["missed_building_id"]
    fp = scene.buildings[missed].footprint
    cells = scene.truth_mask.sample(np.array(fp.representative_point().coords), outside=0)
    assert cells[0] == 1
    assert scene.building_mask.sample(np.array(fp.representative_point().coords), outside=0)[0] == 0
    false = scene.mask_errors["false_polygon"]
    p = np.array(false.representative_point().coords)
    assert scene.building_mask.sample(p, outside=0)[0] == 1 and scene.truth_mask.sample(p, outside=0)[0] == 0


def test_write_scene_files_are_readable(tmp_path):
    import laspy
    import rasterio

    small = generate_scene(seed=1, size_m=40.0)
    paths = write_scene(small, str(tmp_path))
    las = laspy.read(paths["points"])
    assert len(las.x) == len(small.cloud)
    np.testing.assert_allclose(np.asarray(las.x), small.cloud.xyz[:, 0], atol=1e-3)
    np.testing.assert_array_equal(np.asarray(las["truth_roof_shape"]), small.cloud.extra["truth_roof_shape"])
    for name in ("building_mask", "truth_dsm", "truth_dtm", "truth_mask"):
        with rasterio.open(paths[name]) as src:
            assert src.crs.to_epsg() == 32611
            assert src.transform == small.truth_dsm.transform
    with open(paths["truth_buildings"]) as f:
        gj = json.load(f)
    assert len(gj["features"]) == len(small.buildings)
    assert {"building_id", "roof_kind", "eave_z_m", "top_z_m"} <= set(gj["features"][0]["properties"])


def test_bad_parameters_are_refused():
    from roofrecon.core.errors import RoofReconError

    with pytest.raises(RoofReconError, match="size"):
        generate_scene(size_m=5.0)
    with pytest.raises(RoofReconError, match="density"):
        generate_scene(size_m=40.0, density_per_m2=0.0)
    with pytest.raises(RoofReconError, match="buildings"):
        generate_scene(size_m=40.0, n_buildings=50)
    with pytest.raises(RoofReconError, match="points"):
        generate_scene(size_m=3000.0, density_per_m2=6.0)


def test_tiny_and_empty_scenes_work():
    for n in (0, 1):
        s = generate_scene(seed=5, size_m=20.0, n_buildings=n)
        assert len(s.buildings) == n and len(s.cloud) > 1000
        assert (s.truth_mask.array.sum() > 0) == (n > 0)


def _lidar_like(seed=0):
    """A dense, clean cloud: ground plane plus a box building with walls."""
    rng = np.random.default_rng(seed)
    xy = rng.uniform(0, 40, (40 * 40 * 20, 2)) + 600000.0
    z = np.full(len(xy), 50.0)
    inside = (np.abs(xy[:, 0] - 600020.0) < 8) & (np.abs(xy[:, 1] - 600020.0) < 6)
    z[inside] = 59.0
    wall_xy = np.column_stack([np.full(2000, 600012.0), rng.uniform(600014, 600026, 2000)])
    wall_z = rng.uniform(50, 59, 2000)
    xyz = np.vstack([np.column_stack([xy, z]), np.column_stack([wall_xy, wall_z])])
    cls = np.where(xyz[:, 2] > 51, 6, 2).astype(np.uint8)
    return PointCloud(xyz, None, cls, None, {"label": np.arange(len(xyz), dtype=np.int32)})


def test_degrade_to_satellite_thins_adds_noise_keeps_attributes():
    dense = _lidar_like()
    sat = degrade_to_satellite(dense, seed=2, density_per_m2=6.0)
    area = 40.0 * 40.0
    assert len(dense) / area > 15 and 4.0 < len(sat) / area < 8.0
    kept = sat.extra["label"]
    np.testing.assert_array_equal(sat.classification, dense.classification[kept])
    np.testing.assert_array_equal(sat.xyz[:, :2], dense.xyz[kept, :2])
    dz = sat.xyz[:, 2] - dense.xyz[kept, 2]
    ground = (dense.classification[kept] == 2) & (np.abs(sat.xyz[:, 0] - 600020) > 14)
    assert 0.25 < dz[ground].std() < 0.45
    walls = (np.abs(sat.xyz[:, 0] - 600012.0) < 0.05) & (dense.xyz[kept, 2] < 57)
    assert walls.sum() < 0.1 * 2000 * len(sat) / len(dense)
    again = degrade_to_satellite(dense, seed=2, density_per_m2=6.0)
    np.testing.assert_array_equal(again.xyz, sat.xyz)


def test_degrade_real_lidar(shared_data):
    from roofrecon.core.io.point_cloud_io import read_point_cloud

    cloud = read_point_cloud(str(next((shared_data / "ign_lidarhd_rgb").glob("*.laz"))))
    sat = degrade_to_satellite(cloud, seed=0)
    assert len(sat) < 0.8 * len(cloud)
    assert sat.has_rgb and sat.crs_wkt == cloud.crs_wkt


def test_truth_dsm_is_the_roof_faces(scene):
    """Cell centres well inside a curved or sloped face carry that face's height in the DSM."""
    from shapely.prepared import prep

    cx, cy = scene.truth_dsm.cell_centers()
    checked = 0
    for b in scene.buildings:
        for f in b.faces:
            if f["roof_shape"] == 0:  # flat faces carry parapets and HVAC boxes
                continue
            inner = f["polygon"].buffer(-0.6)
            if inner.is_empty:
                continue
            x0, y0, x1, y1 = inner.bounds
            sel = (cx >= x0) & (cx <= x1) & (cy >= y0) & (cy <= y1)
            poly = prep(inner)
            pts = [(x, y) for x, y in zip(cx[sel][:400], cy[sel][:400]) if poly.contains(_pt((x, y)))]
            if not pts:
                continue
            xy = np.array(pts)
            prim = RoofPrimitive(f["plane_id"], b.building_id, f["kind"], f["roof_shape"], f["params"], 0, 0.0)
            np.testing.assert_allclose(scene.truth_dsm.sample(xy), prim.height_at(xy), atol=2e-3)
            checked += 1
    assert checked >= 5


def test_legacy_noise_model_is_the_scene_of_before_the_presets():
    """The default preset must give the scenes the other tests were written on, bit for bit."""
    from roofrecon.core.synthetic.noise_models import LEGACY, noise_model
    from roofrecon.core.synthetic.satellite_noise import StereoArtefacts

    assert noise_model(None) is LEGACY
    assert LEGACY.artefacts() == StereoArtefacts(noise_rms_m=0.4)
    assert LEGACY.with_noise_rms(0.3).artefacts() == StereoArtefacts(noise_rms_m=0.3)
    before = generate_scene(seed=1, size_m=40.0, density_per_m2=6.0, noise_rms_m=0.4)
    for now in (generate_scene(seed=1, size_m=40.0), generate_scene(seed=1, size_m=40.0, noise_model="legacy")):
        np.testing.assert_array_equal(now.cloud.xyz, before.cloud.xyz)
        np.testing.assert_array_equal(now.cloud.rgb, before.cloud.rgb)


def test_every_noise_preset_makes_a_scene_at_its_density():
    from roofrecon.core.synthetic.noise_models import PRESETS

    for name, model in PRESETS.items():
        s = generate_scene(seed=2, size_m=50.0, noise_model=name)
        density = len(s.cloud) / 50.0 ** 2
        assert abs(density / model.density_per_m2 - 1.0) < (0.3 if model.walls_seen else 0.1), name
        assert model.__doc__ is not None


def test_matching_window_keeps_planes_and_rounds_ridges():
    """A wide matching window lowers a gable's ridge by about slope x sigma x 0.8, not its slopes."""
    from roofrecon.core.synthetic.satellite_noise import matching_window_heights

    rng = np.random.default_rng(0)
    xy = rng.uniform(-10, 10, (20 * 20 * 6, 2))
    slope = np.tan(np.radians(30.0))
    plane = np.column_stack([xy, 5.0 + slope * xy[:, 0] + 0.1 * xy[:, 1]])
    inner = np.abs(xy).max(axis=1) < 6
    dz = matching_window_heights(plane, 1.2) - plane[:, 2]
    assert np.abs(dz[inner]).max() < 0.03
    gable = np.column_stack([xy, 8.0 - slope * np.abs(xy[:, 0])])
    ridge = inner & (np.abs(xy[:, 0]) < 0.2)
    slopes = inner & (np.abs(xy[:, 0]) > 4.0)
    drop = gable[:, 2] - matching_window_heights(gable, 1.2)
    assert 0.35 < np.median(drop[ridge]) < 0.7
    assert np.abs(drop[slopes]).max() < 0.05
    np.testing.assert_array_equal(matching_window_heights(gable, 0.0), gable[:, 2])


def test_smooth_noise_model_is_locally_smooth_and_rounds_ridges():
    """The smooth preset: less local scatter than legacy, yet heights far from the true roof."""
    from roofrecon.core.synthetic.scene import TRUTH_BUILDING_ID

    def scatter_and_error(name):
        s = generate_scene(seed=4, size_m=60.0, n_buildings=3, kind="residential", noise_model=name)
        roof = s.cloud.extra[TRUTH_BUILDING_ID] >= 0
        xy, z = s.cloud.xyz[roof, :2], s.cloud.xyz[roof, 2]
        err = z - s.truth_dsm.sample_bilinear(xy)
        # the neighbour-difference of the errors: white noise shows, smooth noise does not
        from scipy.spatial import cKDTree
        _, nb = cKDTree(xy).query(xy, k=2)
        return np.median(np.abs(err - err[nb[:, 1]])), np.sqrt(np.mean(err ** 2))

    legacy_scatter, _ = scatter_and_error("legacy")
    smooth_scatter, smooth_error = scatter_and_error("smooth")
    assert smooth_scatter < 0.5 * legacy_scatter
    assert smooth_error > 0.25


def test_scene_kind_restricts_roof_kinds_and_walls_are_seen_when_asked():
    from roofrecon.core.errors import RoofReconError

    s = generate_scene(seed=1, size_m=70.0, n_buildings=6, kind="residential", noise_model="oblique_walls")
    assert {b.roof_kind for b in s.buildings} == {"gable", "hip", "shed"}
    building = s.cloud.extra["truth_building_id"] >= 0
    wall = building & (s.cloud.extra["truth_roof_shape"] == 255)
    assert wall.sum() > 200
    z_rel = s.cloud.xyz[wall, 2] - np.array([s.buildings[b].ground_z_m for b in s.cloud.extra["truth_building_id"][wall]])
    assert np.percentile(z_rel, 10) < 1.5 and np.percentile(z_rel, 90) > 3.0
    plain = generate_scene(seed=1, size_m=70.0, n_buildings=6, kind="residential", noise_model="smooth")
    assert not (plain.cloud.extra["truth_roof_shape"][plain.cloud.extra["truth_building_id"] >= 0] == 255).any()
    with pytest.raises(RoofReconError, match="scene kind"):
        generate_scene(seed=1, size_m=40.0, kind="suburbs")
    with pytest.raises(RoofReconError, match="noise model"):
        generate_scene(seed=1, size_m=40.0, noise_model="blurry")


def test_degrade_with_noise_model_sees_walls_only_when_asked():
    from roofrecon.core.synthetic.noise_models import degrade_with_noise_model

    dense = _lidar_like()
    wall_of = lambda c: (c.extra["label"] >= 40 * 40 * 20).sum()  # noqa: E731  the wall's points
    assert wall_of(degrade_with_noise_model(dense, "oblique_walls", seed=1)) > 100
    assert wall_of(degrade_with_noise_model(dense, "smooth", seed=1)) < 20
