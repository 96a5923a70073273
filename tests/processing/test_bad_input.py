"""Bad point cloud inputs give a QgsProcessingException naming the file and the problem, and no output."""
from __future__ import annotations

import numpy as np
import pytest
from qgis.core import QgsProcessingException

from roofrecon.core.point_cloud import PointCloud
from roofrecon.core.io.point_cloud_io import write_point_cloud


def _run_ground_filter(points, tmp_path, **extra):
    import processing
    params = {"POINTS": str(points), "OUTPUT_POINTS": str(tmp_path / "out.laz"),
              "OUTPUT_DTM": str(tmp_path / "dtm.tif")}
    params.update(extra)
    return processing.run("roofrecon:groundfilter", params)


def _assert_nothing_written(tmp_path):
    assert not (tmp_path / "out.laz").exists() and not (tmp_path / "dtm.tif").exists()


@pytest.mark.parametrize("name, content, message", [
    ("missing.laz", None, "not found"),
    ("empty.laz", b"", "empty"),
    ("garbage.laz", b"GARBAGE" * 100, "Cannot read"),
    ("nan.xyz", b"1 2 3\nnan 5 6\n7 8 9\n", "NaN"),
])
def test_bad_point_files_are_refused_by_name(roofrecon_provider, tmp_path, name, content, message):
    path = tmp_path / name
    if content is not None:
        path.write_bytes(content)
    with pytest.raises(QgsProcessingException) as err:
        _run_ground_filter(path, tmp_path)
    text = str(err.value)
    assert name in text or message == "not found"
    assert message in text
    _assert_nothing_written(tmp_path)


def test_cloud_without_crs_needs_the_crs_parameter(roofrecon_provider, tmp_path):
    rng = np.random.default_rng(0)
    xyz = np.column_stack([rng.random(3000) * 40 + 478000, rng.random(3000) * 40 + 3638000, rng.random(3000) * 0.2])
    path = write_point_cloud(str(tmp_path / "nocrs.laz"), PointCloud(xyz))
    with pytest.raises(QgsProcessingException, match="no CRS"):
        _run_ground_filter(path, tmp_path)
    _assert_nothing_written(tmp_path)
    result = _run_ground_filter(path, tmp_path, CRS="EPSG:32611")
    from roofrecon.core.raster import read_raster
    assert "UTM zone 11N" in read_raster(result["OUTPUT_DTM"]).crs_wkt
