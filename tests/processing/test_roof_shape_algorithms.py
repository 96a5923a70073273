"""Roof shape algorithms through processing.run: synthesize -> train -> segment, batch-style reruns."""
from __future__ import annotations

import json
import os

import numpy as np
import pytest

pytest.importorskip("torch")


def _scene_points(tmp_path, seed=3, size=60.0):
    from roofrecon.core.point_cloud import CLUSTER_ID
    from roofrecon.core.io.point_cloud_io import write_point_cloud
    from roofrecon.core.synthetic.scene import generate_scene

    cloud = generate_scene(seed=seed, size_m=size).cloud
    cloud = cloud.with_dimension(CLUSTER_ID, cloud.extra["truth_building_id"])
    path = str(tmp_path / f"scene{seed}.laz")
    write_point_cloud(path, cloud)
    return path, cloud


def _footprints(cloud):
    from qgis.core import QgsFeature, QgsField, QgsGeometry, QgsPointXY, QgsVectorLayer
    from qgis.PyQt.QtCore import QVariant

    layer = QgsVectorLayer("Polygon?crs=EPSG:32611", "footprints", "memory")
    layer.dataProvider().addAttributes([QgsField("cluster_id", QVariant.Int)])
    layer.updateFields()
    bid = cloud.extra["truth_building_id"]
    for b in np.unique(bid[bid >= 0]):
        xy = cloud.xyz[bid == b, :2]
        (x0, y0), (x1, y1) = xy.min(axis=0), xy.max(axis=0)
        f = QgsFeature(layer.fields())
        f.setGeometry(QgsGeometry.fromPolygonXY([[QgsPointXY(x0, y0), QgsPointXY(x1, y0), QgsPointXY(x1, y1),
                                                  QgsPointXY(x0, y1)]]))
        f.setAttributes([int(b)])
        layer.dataProvider().addFeature(f)
    return layer


def test_synthesize_train_and_segment_chain(roofrecon_provider, tmp_path):
    import processing

    from roofrecon.core.io.point_cloud_io import read_point_cloud

    roofs = processing.run("roofrecon:synthesizeroofs", {"N_ROOFS": 12, "SOURCE": 0, "POINTS_PER_ROOF": 256,
                                                         "SEED": 1, "OUTPUT_POINTS": str(tmp_path / "roofs.laz")})
    cloud = read_point_cloud(roofs["OUTPUT_POINTS"])
    assert len(np.unique(cloud.extra["cluster_id"])) == 12
    assert set(np.unique(cloud.extra["truth_roof_shape"])) <= {0, 1, 2, 3}

    model_path = str(tmp_path / "tuned.pt")
    trained = processing.run("roofrecon:trainroofshape", {
        "POINTS": roofs["OUTPUT_POINTS"], "EPOCHS": 2, "BATCH_SIZE": 4, "VALIDATION_SHARE": 0.25,
        "INITIAL_MODEL": "", "AVERAGE_LAST": 2, "SEED": 0, "OUTPUT_MODEL": model_path})
    assert os.path.exists(model_path) and os.path.exists(str(tmp_path / "tuned.json"))
    assert 0.0 <= trained["VAL_ACCURACY"] <= 1.0
    meta = json.load(open(str(tmp_path / "tuned.json")))
    assert meta["training"]["averaged_epochs"] == 2 and meta["history"][-1]["averaged_epochs"] == 2

    points, scene = _scene_points(tmp_path)
    result = processing.run("roofrecon:segmentroofshapes", {
        "POINTS": points, "MODEL": model_path, "FOOTPRINTS": _footprints(scene), "SEED": 0,
        "OUTPUT_POINTS": str(tmp_path / "shapes.laz"), "OUTPUT_FOOTPRINTS": "memory:"})
    out = read_point_cloud(result["OUTPUT_POINTS"])
    inside = out.extra["cluster_id"] >= 0
    assert np.all(out.extra["roof_shape"][inside] <= 3) and np.all(out.extra["roof_shape"][~inside] == 255)
    layer = result["OUTPUT_FOOTPRINTS"]
    if isinstance(layer, str):
        from qgis.core import QgsProcessingUtils
        layer = QgsProcessingUtils.mapLayerFromString(layer, None) or layer
    shapes = [f["roof_shape"] for f in layer.getFeatures()]
    assert shapes and all(s in ("flat", "sloped", "cylindrical", "spherical") for s in shapes)


def test_modeler_chain_over_two_tiles_with_the_shipped_model(one_step_model, tmp_path):
    """A Graphical Modeler model wrapping 'Segment roof shapes', run over two tiles as batch mode does."""
    from roofrecon.core.evaluation.metrics import roof_shape_accuracy
    from roofrecon.core.io.point_cloud_io import read_point_cloud

    run = one_step_model("segmentroofshapes", {"SEED": 0})
    for seed in (5, 6):
        points, _ = _scene_points(tmp_path, seed=seed, size=120.0)
        out = read_point_cloud(run(points, str(tmp_path / f"out{seed}.laz")))
        inside = out.extra["cluster_id"] >= 0
        accuracy, _, _ = roof_shape_accuracy(out.extra["truth_roof_shape"][inside], out.extra["roof_shape"][inside])
        assert accuracy > 0.7   # 0.76 and 0.87 with the shipped weights (7 buildings per tile)


def test_points_without_clusters_are_refused(roofrecon_provider, tmp_path):
    import processing
    from qgis.core import QgsProcessingException

    from roofrecon.core.point_cloud import PointCloud
    from roofrecon.core.io.point_cloud_io import write_point_cloud

    path = str(tmp_path / "plain.laz")
    write_point_cloud(path, PointCloud(np.random.default_rng(0).uniform(0, 10, (50, 3))))
    with pytest.raises(QgsProcessingException, match="cluster_id"):
        processing.run("roofrecon:segmentroofshapes", {"POINTS": path, "OUTPUT_POINTS": str(tmp_path / "o.laz")})


def test_views_are_an_advanced_parameter_passed_to_the_network(roofrecon_provider, tmp_path):
    import processing
    from qgis.core import QgsApplication

    from roofrecon.core.io.point_cloud_io import read_point_cloud
    from roofrecon.core.roof_shape import segment_roof_shapes
    from roofrecon.qgis_compat import PARAMETER_ADVANCED

    for name in ("roofrecon:segmentroofshapes", "roofrecon:reconstruct"):
        views = QgsApplication.processingRegistry().algorithmById(name).parameterDefinition("VIEWS")
        assert views is not None and views.defaultValue() == 1 and views.flags() & PARAMETER_ADVANCED
    points, scene = _scene_points(tmp_path)
    result = processing.run("roofrecon:segmentroofshapes", {"POINTS": points, "VIEWS": 4, "SEED": 0,
                                                            "OUTPUT_POINTS": str(tmp_path / "views.laz")})
    out = read_point_cloud(result["OUTPUT_POINTS"])
    expected, _ = segment_roof_shapes(scene.xyz, scene.extra["truth_building_id"], scene.rgb, views=4)
    np.testing.assert_array_equal(out.extra["roof_shape"], expected)
