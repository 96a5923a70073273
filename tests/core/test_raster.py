"""GeoTIFF I/O and grid sampling."""
from __future__ import annotations

import numpy as np
import pytest
from affine import Affine
from rasterio.crs import CRS

from roofrecon.core.errors import RoofReconError
from roofrecon.core.raster import Raster, grid_for_bounds, read_raster, write_raster


def test_geotiff_round_trip_keeps_crs_transform_nodata(tmp_path):
    t = Affine(0.5, 0, 478000.0, 0, -0.5, 3638100.0)
    a = np.arange(12, dtype=np.float32).reshape(3, 4)
    a[1, 1] = -9999
    path = write_raster(str(tmp_path / "r.tif"), Raster(a, t, CRS.from_epsg(32611).to_wkt(), -9999.0))
    back = read_raster(path)
    np.testing.assert_array_equal(back.array, a)
    assert back.transform == t and back.nodata == -9999
    assert CRS.from_wkt(back.crs_wkt).to_epsg() == 32611
    assert not back.valid()[1, 1] and back.valid().sum() == 11


def test_sample_uses_the_geotransform_and_marks_outside_and_nodata():
    a = np.array([[1, 2], [3, -1]], dtype=np.float32)
    r = Raster(a, Affine(1, 0, 100, 0, -1, 200), None, -1)
    values = r.sample(np.array([[100.5, 199.5], [101.5, 199.5], [100.5, 198.5], [101.5, 198.5], [99, 199]]))
    np.testing.assert_array_equal(values[:3], [1, 2, 3])
    assert np.isnan(values[3]) and np.isnan(values[4])


def test_grid_for_bounds_covers_the_bounds():
    t, (rows, cols) = grid_for_bounds(10.2, 20.1, 19.9, 25.3, 0.5)
    r = Raster(np.zeros((rows, cols)), t)
    xmin, ymin, xmax, ymax = r.bounds
    assert xmin <= 10.2 and ymin <= 20.1 and xmax > 19.9 and ymax >= 25.3


def test_unreadable_raster_names_the_file(tmp_path):
    (tmp_path / "broken.tif").write_bytes(b"II*\x00garbage")
    with pytest.raises(RoofReconError, match="broken.tif"):
        read_raster(str(tmp_path / "broken.tif"))
    with pytest.raises(RoofReconError, match="not found"):
        read_raster(str(tmp_path / "missing.tif"))


def test_set_at_is_true_on_valid_positive_cells_only():
    mask = Raster(np.array([[1, 0], [255, 3]], np.uint8), Affine(1.0, 0, 10.0, 0, -1.0, 22.0), None, 255)
    xy = np.array([[10.5, 21.5], [11.5, 21.5], [10.5, 20.5], [11.5, 20.5], [50.0, 50.0]])
    is_set, inside = mask.set_at(xy)
    assert is_set.tolist() == [True, False, False, True, False]    # 0 unset, 255 nodata, off the grid
    assert inside.tolist() == [True, True, True, True, False]
