"""Point cloud I/O: LAS/LAZ round trips at UTM offsets, extra dims, CRS, colour depth, bad files."""
from __future__ import annotations

import numpy as np
import pytest
from rasterio.crs import CRS

from roofrecon.core.errors import RoofReconError
from roofrecon.core.point_cloud import PointCloud
from roofrecon.core.io.point_cloud_io import read_point_cloud, write_point_cloud

UTM11 = CRS.from_epsg(32611).to_wkt()


def _cloud(n=500, seed=0, rgb=True):
    rng = np.random.default_rng(seed)
    xyz = rng.random((n, 3)) * [200, 200, 30] + [478123.4567, 3638765.4321, 50.0]
    return PointCloud(
        xyz, rng.random((n, 3)) if rgb else None, rng.integers(1, 7, n), rng.random(n) < 0.1,
        {"cluster_id": rng.integers(-1, 5, n), "roof_shape": rng.integers(0, 4, n),
         "roof_shape_prob": rng.random(n), "primitive_id": rng.integers(-1, 9, n),
         "truth_plane_id": rng.integers(-1, 100, n).astype(np.int32)},
        UTM11)


@pytest.mark.parametrize("ext", [".las", ".laz"])
def test_las_round_trip_keeps_millimetres_at_utm_offsets_and_every_attribute(tmp_path, ext):
    cloud = _cloud()
    path = write_point_cloud(str(tmp_path / f"c{ext}"), cloud)
    back = read_point_cloud(path)
    assert back.xyz.dtype == np.float64
    assert np.abs(back.xyz - cloud.xyz).max() <= 0.0005 + 1e-9
    assert np.abs(back.rgb - cloud.rgb).max() < 1.0 / 65535 + 1e-6
    np.testing.assert_array_equal(back.classification, cloud.classification)
    np.testing.assert_array_equal(back.synthetic, cloud.synthetic)
    for name in ("cluster_id", "roof_shape", "primitive_id", "truth_plane_id"):
        np.testing.assert_array_equal(back.extra[name], cloud.extra[name])
    assert back.extra["cluster_id"].dtype == np.int32
    assert back.extra["roof_shape"].dtype == np.uint8
    assert back.extra["roof_shape_prob"].dtype == np.float32
    assert CRS.from_wkt(back.crs_wkt).to_epsg() == 32611


def test_las_without_colour_reads_as_no_rgb(tmp_path):
    path = write_point_cloud(str(tmp_path / "c.laz"), _cloud(rgb=False))
    assert read_point_cloud(path).rgb is None


def test_eight_bit_colour_in_sixteen_bit_fields_is_normalised(tmp_path):
    import laspy

    header = laspy.LasHeader(point_format=3, version="1.2")
    las = laspy.LasData(header)
    las.x, las.y, las.z = np.arange(4.0), np.arange(4.0), np.arange(4.0)
    las.red = las.green = las.blue = np.array([0, 100, 200, 255], np.uint16)
    las.write(str(tmp_path / "eight.las"))
    rgb = read_point_cloud(str(tmp_path / "eight.las")).rgb
    np.testing.assert_allclose(rgb[:, 0], [0, 100 / 255, 200 / 255, 1.0], atol=1e-6)


def test_text_and_ply_clouds(tmp_path):
    xyz = np.array([[478000.123, 3638000.456, 12.5], [478001.0, 3638001.0, 13.0], [478002.0, 3638000.0, 14.0]])
    np.savetxt(tmp_path / "plain.xyz", np.column_stack([xyz, [[255, 0, 0]] * 3]), fmt="%.3f")
    c = read_point_cloud(str(tmp_path / "plain.xyz"))
    np.testing.assert_allclose(c.xyz, xyz)
    np.testing.assert_allclose(c.rgb[0], [1, 0, 0])
    (tmp_path / "named.csv").write_text("X,Y,Z,Classification\n1,2,3,6\n4,5,6,2\n")
    c = read_point_cloud(str(tmp_path / "named.csv"))
    np.testing.assert_array_equal(c.classification, [6, 2])
    import open3d as o3d
    pcd = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(xyz))
    o3d.io.write_point_cloud(str(tmp_path / "c.ply"), pcd)
    np.testing.assert_allclose(read_point_cloud(str(tmp_path / "c.ply")).xyz, xyz, atol=1e-6)


def test_user_crs_fills_a_missing_one_and_require_crs_refuses_none(tmp_path):
    cloud = _cloud()
    cloud.crs_wkt = None
    path = write_point_cloud(str(tmp_path / "nocrs.laz"), cloud)
    with pytest.raises(RoofReconError, match="no CRS"):
        read_point_cloud(path, require_crs=True)
    assert CRS.from_wkt(read_point_cloud(path, crs_wkt=UTM11).crs_wkt).to_epsg() == 32611


@pytest.mark.parametrize("content, message", [
    (None, "not found"),
    (b"", "empty"),
    (b"this is not a point cloud at all" * 10, "Cannot read"),
])
def test_bad_files_name_the_file_and_the_problem(tmp_path, content, message):
    path = tmp_path / "bad.laz"
    if content is not None:
        path.write_bytes(content)
    with pytest.raises(RoofReconError, match=message) as err:
        read_point_cloud(str(path))
    assert "bad.laz" in str(err.value)


def test_truncated_laz_is_refused(tmp_path):
    path = write_point_cloud(str(tmp_path / "full.laz"), _cloud(5000))
    data = open(path, "rb").read()
    (tmp_path / "cut.laz").write_bytes(data[: len(data) // 2])
    with pytest.raises(RoofReconError, match="cut.laz"):
        read_point_cloud(str(tmp_path / "cut.laz"))


def test_nan_coordinates_are_refused_on_read_and_write(tmp_path):
    (tmp_path / "nan.xyz").write_text("1 2 3\nnan 2 3\n4 5 inf\n")
    with pytest.raises(RoofReconError, match="2 points with NaN"):
        read_point_cloud(str(tmp_path / "nan.xyz"))
    cloud = _cloud(10)
    cloud.xyz[3, 0] = np.nan
    with pytest.raises(RoofReconError, match="NaN"):
        write_point_cloud(str(tmp_path / "out.laz"), cloud)
    assert not (tmp_path / "out.laz").exists()


def test_failed_write_leaves_no_partial_file(tmp_path):
    with pytest.raises(RoofReconError):
        write_point_cloud(str(tmp_path / "out.ply"), _cloud(10))
    assert list(tmp_path.iterdir()) == []


def test_real_lidar_samples_read_with_crs_colour_and_classes(shared_data):
    ign = read_point_cloud(str(next((shared_data / "ign_lidarhd_rgb").glob("*.laz"))))
    assert len(ign) == 70840 and ign.has_rgb
    assert CRS.from_wkt(ign.crs_wkt).to_epsg() == 2154
    assert {2, 6} <= set(np.unique(ign.classification))
    barth = read_point_cloud(str(next((shared_data / "ign_st_barth").glob("*.laz"))))
    assert barth.crs_wkt is None and not barth.has_rgb
