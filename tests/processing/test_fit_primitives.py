"""Fit roof primitives through processing.run, the Graphical Modeler (two tiles, as batch mode) and
qgis_process, on synthetic tiles with truth roof shapes standing in for the classifier's labels."""
from __future__ import annotations

import json
import os
import re
import subprocess

import numpy as np
import pytest

synthetic_scene = pytest.importorskip("roofrecon.core.synthetic.scene")


def _labelled_tile(folder, seed, size=60.0):
    from roofrecon.core.point_cloud import CLUSTER_ID, ROOF_SHAPE
    from roofrecon.core.io.point_cloud_io import write_point_cloud

    scene = synthetic_scene.generate_scene(seed=seed, size_m=size)
    cloud = scene.cloud
    cloud = cloud.with_dimension(CLUSTER_ID, cloud.extra["truth_building_id"])
    cloud = cloud.with_dimension(ROOF_SHAPE, cloud.extra["truth_roof_shape"])
    return write_point_cloud(str(folder / f"labelled{seed}.laz"), cloud), cloud


@pytest.fixture(scope="module")
def tile(tmp_path_factory):
    return _labelled_tile(tmp_path_factory.mktemp("prim"), 21)


def _layer(value):
    from qgis.core import QgsVectorLayer

    return QgsVectorLayer(value, "primitives", "ogr") if isinstance(value, str) else value


def test_fit_primitives_writes_ids_and_one_row_per_primitive(roofrecon_provider, tile, tmp_path):
    import processing

    from roofrecon.core.io.point_cloud_io import read_point_cloud
    from roofrecon.core.evaluation.segmentation_quality import segmentation_quality

    path, cloud = tile
    params = {"POINTS": path, "METHOD": 0, "SEED": 3, "OUTPUT_POINTS": str(tmp_path / "p.laz"),
              "PRIMITIVES": str(tmp_path / "primitives.gpkg")}
    result = processing.run("roofrecon:fitprimitives", params)
    out = read_point_cloud(result["OUTPUT_POINTS"])
    pid = out.extra["primitive_id"]
    labelled = out.extra["roof_shape"] < 4
    # satellite-like edges smear down to the ground: those points rightly fit no roof primitive
    assert np.all(pid[~labelled] == -1) and np.mean(pid[labelled] >= 0) > 0.6
    layer = _layer(result["PRIMITIVES"])
    rows = list(layer.getFeatures())
    assert sorted(f["primitive_id"] for f in rows) == sorted(np.unique(pid[pid >= 0]).tolist())
    for f in rows:
        members = pid == f["primitive_id"]
        assert f["n_inliers"] == members.sum()
        assert f["building_id"] == int(np.unique(out.extra["cluster_id"][members])[0])
        assert f["kind"] in ("plane", "cylinder", "sphere") and f["shape"] in ("flat", "sloped", "cylindrical",
                                                                                "spherical")
        assert f.geometry().area() > 0
        if f["kind"] == "plane":
            assert f["normal_z"] > 0 and 0 <= f["slope_deg"] < 90
        else:
            assert f["radius"] > 0
    truth = np.where(cloud.extra["truth_plane_id"] >= 0,
                     cloud.extra["truth_building_id"] * 1000 + cloud.extra["truth_plane_id"], -1)
    q = segmentation_quality(truth, pid, min_true_points=30, ignore_unlabelled=True)
    assert q.completeness >= 0.6 and q.correctness >= 0.6
    again = processing.run("roofrecon:fitprimitives", dict(params, OUTPUT_POINTS=str(tmp_path / "p2.laz"),
                                                            PRIMITIVES="memory:"))
    assert np.array_equal(read_point_cloud(again["OUTPUT_POINTS"]).extra["primitive_id"], pid)


def test_missing_labels_are_refused(roofrecon_provider, tmp_path):
    import processing
    from qgis.core import QgsProcessingException

    from roofrecon.core.io.point_cloud_io import write_point_cloud

    cloud = synthetic_scene.generate_scene(seed=2, size_m=30.0).cloud
    path = write_point_cloud(str(tmp_path / "raw.laz"), cloud)
    with pytest.raises(QgsProcessingException, match="cluster_id"):
        processing.run("roofrecon:fitprimitives", {"POINTS": path, "OUTPUT_POINTS": str(tmp_path / "o.laz"),
                                                   "PRIMITIVES": "memory:"})


def test_thresholds_tighten_for_a_lidar_clean_roof(roofrecon_provider, tmp_path):
    """A flat roof with a slab 0.45 m higher in 0.02 m noise: with the measured noise (the default) the
    slab is a primitive of its own and the log names the tightened threshold; without it, not."""
    import processing
    from qgis.core import QgsProcessingFeedback

    from roofrecon.core.point_cloud import CLUSTER_ID, ROOF_SHAPE, PointCloud
    from roofrecon.core.io.point_cloud_io import read_point_cloud, write_point_cloud

    rng = np.random.default_rng(4)
    xy = rng.random((6000, 2)) * 20.0 + [500_000.0, 6_600_000.0]
    slab = (np.abs(xy - xy.min(axis=0) - 10.0) < 3.0).all(axis=1)
    cloud = PointCloud(np.c_[xy, 10.0 + 0.45 * slab + rng.normal(0, 0.02, len(xy))])
    cloud = cloud.with_dimension(CLUSTER_ID, np.zeros(len(xy), np.int32))
    cloud = cloud.with_dimension(ROOF_SHAPE, np.zeros(len(xy), np.uint8))
    path = write_point_cloud(str(tmp_path / "lidar.laz"), cloud)

    class Log(QgsProcessingFeedback):
        text = ""

        def pushInfo(self, info):
            Log.text += info + "\n"

    slab_alone = {}
    for adapt in (True, False):
        out = processing.run("roofrecon:fitprimitives", {
            "POINTS": path, "ADAPT_TO_NOISE": adapt, "OUTPUT_POINTS": str(tmp_path / f"o{adapt}.laz"),
            "PRIMITIVES": "memory:"}, feedback=Log())
        pid = read_point_cloud(out["OUTPUT_POINTS"]).extra["primitive_id"]
        main = np.bincount(pid[slab & (pid >= 0)]).argmax()
        slab_alone[adapt] = np.mean(pid[~slab] == main) < 0.02
    assert slab_alone == {True: True, False: False}
    used = re.findall(r"inlier threshold ([0-9.]+) m", Log.text)
    assert len(used) == 1 and float(used[0]) < 0.2  # logged once: the run without adaptation keeps 0.5


def test_in_a_model_over_two_tiles(one_step_model, tmp_path):
    from roofrecon.core.io.point_cloud_io import read_point_cloud

    run = one_step_model("fitprimitives", {"METHOD": 2})
    for seed in (31, 32):
        path, _ = _labelled_tile(tmp_path, seed, 40.0)
        fitted = read_point_cloud(run(path, str(tmp_path / f"fit{seed}.laz")))
        assert (fitted.extra["primitive_id"] >= 0).any()


def test_through_qgis_process(qgis_process, tile, tmp_path):
    exe, env = qgis_process
    path, _ = tile
    proc = subprocess.run([exe, "run", "roofrecon:fitprimitives", "--json", "--", f"POINTS={path}",
                           "METHOD=3", f"OUTPUT_POINTS={tmp_path / 'q.laz'}",
                           f"PRIMITIVES={tmp_path / 'q.gpkg'}"], env=env, capture_output=True, text=True,
                          timeout=600)
    assert proc.returncode == 0, proc.stdout[-2000:] + proc.stderr[-2000:]
    results = json.loads(proc.stdout[proc.stdout.index("{"):])["results"]
    assert os.path.exists(results["OUTPUT_POINTS"])
