"""Ground filter and DTM: cloth simulation on small synthetic terrains with buildings."""
from __future__ import annotations

import numpy as np
import pytest

from roofrecon.core.preparation import ground_filter as gf
from roofrecon.core.errors import Canceled, RoofReconError
from roofrecon.core.preparation.ground_filter import dtm_from_ground, fill_voids, ground_filter
from roofrecon.core.progress import Progress

ORIGIN = np.array([500000.0, 4000000.0])


def terrain(xy):
    return 100.0 + 0.03 * xy[:, 0] + 2.0 * np.sin(xy[:, 1] / 40.0)


def scene(size=200.0, density=2.0, noise=0.3, buildings=((100, 100, 100, 60, 15.0),), seed=0):
    """Sloped terrain with box buildings (cx, cy, width, depth, height); returns xyz, is_building."""
    rng = np.random.default_rng(seed)
    n = int(size * size * density)
    local = rng.uniform(0, size, (n, 2))
    z = terrain(local) + rng.normal(0, noise, n)
    building = np.zeros(n, bool)
    for cx, cy, w, d, h in buildings:
        inside = (np.abs(local[:, 0] - cx) < w / 2) & (np.abs(local[:, 1] - cy) < d / 2)
        z[inside] += h
        building |= inside
    return np.c_[local + ORIGIN, z], building


def test_wide_building_is_not_ground_and_terrain_is():
    xyz, building = scene()
    ground = ground_filter(xyz)
    assert ground.dtype == bool and ground.shape == (len(xyz),)
    assert ground[building].mean() < 0.001  # a 100 m x 60 m roof must not become ground
    assert ground[~building].mean() > 0.85  # 0.3 m noise against a 0.5 m threshold


def test_dtm_fills_the_void_under_the_building():
    xyz, building = scene()
    ground = ground_filter(xyz)
    bounds = (*xyz[:, :2].min(axis=0), *xyz[:, :2].max(axis=0))
    dtm = dtm_from_ground(xyz[ground], bounds, 1.0, crs_wkt="EPSG:32631")
    assert dtm.array.dtype == np.float32
    assert dtm.nodata is not None and dtm.valid().all()
    assert dtm.crs_wkt == "EPSG:32631"
    x, y = dtm.cell_centers()
    truth = terrain(np.c_[x.ravel(), y.ravel()] - ORIGIN).reshape(x.shape)
    err = np.abs(dtm.array - truth)
    assert np.percentile(err, 68) < 0.3
    assert (err < 1.0).mean() > 0.98
    row, col, _ = dtm.cell_index(ORIGIN[None, :] + [[100.0, 100.0]])  # centre of the building
    assert err[row[0], col[0]] < 1.0


def test_single_flat_plane_is_all_ground():
    rng = np.random.default_rng(1)
    xyz = np.c_[rng.uniform(0, 80, (20000, 2)), np.full(20000, 12.0)]
    assert ground_filter(xyz).all()


def test_duplicated_points_get_the_same_flag():
    xyz, building = scene(size=120, buildings=((60, 60, 30, 30, 8.0),))
    doubled = np.concatenate([xyz, xyz])
    ground = ground_filter(doubled)
    assert np.array_equal(ground[: len(xyz)], ground[len(xyz):])
    assert ground[: len(xyz)][building].mean() < 0.01


def test_tiles_report_progress_and_cancel(monkeypatch):
    monkeypatch.setattr(gf, "TILE_CORE_M", 60.0)
    monkeypatch.setattr(gf, "TILE_MARGIN_M", 40.0)
    xyz, building = scene(size=180, density=1.0, buildings=((90, 90, 50, 40, 10.0),))
    reports = []
    ground = ground_filter(xyz, progress=Progress(reports.append))
    assert len(reports) >= 9 and reports[-1] == pytest.approx(1.0)
    assert ground[building].mean() < 0.01 and ground[~building].mean() > 0.85
    with pytest.raises(Canceled):
        ground_filter(xyz, progress=Progress(is_canceled=lambda: True))


def test_bad_parameters_are_refused():
    with pytest.raises(RoofReconError):
        ground_filter(np.zeros((0, 3)))
    with pytest.raises(RoofReconError):
        ground_filter(np.zeros((10, 3)), rigidness=5)
    with pytest.raises(RoofReconError):
        dtm_from_ground(np.array([[0.0, 0.0, 1.0]]), (100.0, 100.0, 200.0, 200.0))


def test_fill_voids_interpolates_linearly_inside_and_nearest_outside():
    rows, cols = np.mgrid[0:40, 0:50]
    ramp = 2.0 * rows + 0.5 * cols
    grid = ramp.astype(float)
    grid[10:25, 15:35] = np.nan      # an inner void: a plane is reproduced exactly
    grid[:, 45:] = np.nan            # a void on the edge: outside the border hull
    filled = fill_voids(grid)
    assert np.isfinite(filled).all()
    assert np.allclose(filled[10:25, 15:35], ramp[10:25, 15:35], atol=1e-6)
    assert np.all(filled[:, 45:] <= ramp[:, 44:45] + 1e-6)
    with pytest.raises(RoofReconError):
        fill_voids(np.full((3, 3), np.nan))


def test_cloth_simulation_prints_nothing_on_stdout():
    """qgis_process --json reads standard output: CSF's own printf must not reach it."""
    import subprocess
    import sys
    from pathlib import Path

    plugins = Path(__file__).resolve().parents[2] / ".build" / "plugins"
    code = ("import numpy as np; from roofrecon.core.preparation.ground_filter import ground_filter; "
            "rng = np.random.default_rng(0); xyz = np.c_[rng.uniform(0, 50, (5000, 2)), rng.normal(0, .1, 5000)]; "
            "print('ground', int(ground_filter(xyz).sum()))")
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120,
                          env={**__import__("os").environ, "PYTHONPATH": str(plugins)})
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout.startswith("ground ") and "Configuring" not in proc.stdout


def test_ground_inside_the_building_mask_stays_out_of_the_dtm():
    from roofrecon.core.preparation.ground_filter import ground_outside_buildings
    from roofrecon.core.raster import Raster, grid_for_bounds

    # A low roof on a hillside taken for ground (as the cloth does when a house's uphill side is at
    # ground level): with the footprint mask, the DTM under it is the terrain around it, not the roof.
    xyz, building = scene(buildings=((100, 100, 30, 20, 3.0),))
    ground = np.ones(len(xyz), bool)
    bounds = (*xyz[:, :2].min(axis=0), *xyz[:, :2].max(axis=0))
    transform, shape = grid_for_bounds(*bounds, 1.0)
    mask = Raster(np.zeros(shape, np.uint8), transform)
    x, y = mask.cell_centers()
    mask.array[(np.abs(x - ORIGIN[0] - 100) < 16) & (np.abs(y - ORIGIN[1] - 100) < 11)] = 1
    messages = []
    kept = ground_outside_buildings(xyz, ground, mask, Progress(log=messages.append))
    assert not kept[building].any() and kept[~building].mean() > 0.97
    assert "left out of the DTM" in messages[0]
    centre = ORIGIN[None, :] + [[100.0, 100.0]]
    truth = terrain(centre - ORIGIN)[0]
    with_mask = dtm_from_ground(xyz[kept], bounds, 1.0).sample(centre)[0]
    without = dtm_from_ground(xyz[ground], bounds, 1.0).sample(centre)[0]
    assert abs(with_mask - truth) < 0.5 and without - truth > 2.0
    # A mask over every ground point is not used; one off the cloud is refused.
    mask.array[:] = 1
    np.testing.assert_array_equal(ground_outside_buildings(xyz, ground, mask), ground)
    far = Raster(mask.array, transform * transform.translation(1e6, 0))
    with pytest.raises(RoofReconError, match="does not overlap"):
        ground_outside_buildings(xyz, ground, far)


def test_roof_edges_smeared_into_the_ground_do_not_lift_the_terrain_under_a_building():
    from roofrecon.core.preparation.ground_filter import ground_outside_buildings
    from roofrecon.core.raster import Raster, grid_for_bounds

    # Stereo matching drags a roof's edge down into the ground beside it: the "ground" within 1.5 m
    # of the 30 x 20 m footprint stands 1.5 m high, and interpolated under the house it would lift
    # the terrain there; the 2 m margin leaves that rim out.
    xyz, building = scene(buildings=((100, 100, 30, 20, 8.0),), noise=0.1)
    local = xyz[:, :2] - ORIGIN
    outside = np.maximum(np.abs(local[:, 0] - 100) - 15, np.abs(local[:, 1] - 100) - 10)
    rim = ~building & (outside < 1.5)
    xyz[rim, 2] += 1.5
    ground = ~building
    bounds = (*xyz[:, :2].min(axis=0), *xyz[:, :2].max(axis=0))
    transform, shape = grid_for_bounds(*bounds, 0.5)
    mask = Raster(np.zeros(shape, np.uint8), transform)
    x, y = mask.cell_centers()
    mask.array[(np.abs(x - ORIGIN[0] - 100) < 15) & (np.abs(y - ORIGIN[1] - 100) < 10)] = 1
    centre = ORIGIN[None, :] + [[100.0, 100.0]]
    truth = terrain(centre - ORIGIN)[0]
    errors = {}
    for margin in (0.0, 2.0):
        kept = ground_outside_buildings(xyz, ground, mask, margin_m=margin)
        errors[margin] = dtm_from_ground(xyz[kept], bounds, 0.5).sample(centre)[0] - truth
        assert kept[rim].mean() < 0.05 if margin else kept[rim].mean() > 0.6  # (the rim's corners lie farther)
    assert errors[0.0] > 0.6 and abs(errors[2.0]) < 0.3, errors


def test_a_mask_far_larger_than_the_cloud_gives_the_same_ground():
    from affine import Affine

    from roofrecon.core.preparation.ground_filter import ground_outside_buildings
    from roofrecon.core.raster import Raster, grid_for_bounds

    # A city-wide mask around a small tile: only its window under the points is worked on, and the
    # ground left for the DTM is the same as with a mask cut to the tile.
    xyz, building = scene(size=60.0, buildings=((30, 30, 12, 8, 6.0),), noise=0.1)
    bounds = (*xyz[:, :2].min(axis=0), *xyz[:, :2].max(axis=0))
    transform, shape = grid_for_bounds(*bounds, 0.5)
    small = Raster(np.zeros(shape, np.uint8), transform)
    x, y = small.cell_centers()
    small.array[(np.abs(x - ORIGIN[0] - 30) < 6) & (np.abs(y - ORIGIN[1] - 30) < 4)] = 1
    big = np.zeros((shape[0] + 3000, shape[1] + 3000), np.uint8)
    big[1000:1000 + shape[0], 2000:2000 + shape[1]] = small.array
    big[1000 + shape[0] + 10:, :] = 1   # other buildings far from the tile
    wide = Raster(big, transform * Affine.translation(-2000, -1000))
    a = ground_outside_buildings(xyz, ~building, small)
    b = ground_outside_buildings(xyz, ~building, wide)
    np.testing.assert_array_equal(a, b)
    assert a.sum() < (~building).sum()  # the margin took some ground
