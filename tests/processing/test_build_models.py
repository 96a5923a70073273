"""'Build 3D models' through processing.run: layers, CityJSON and OBJ from labelled points."""
from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from roofrecon.core.point_cloud import PointCloud
from roofrecon.core.io.point_cloud_io import write_point_cloud
from roofrecon.core.raster import write_raster
from roofrecon.qgis_compat import HAS_POLYHEDRAL_SURFACE, solid_patches


def _labelled_inputs(mr, folder, **scene):
    """Labelled points of a scene of model roofs (model_roofs.scene(**scene)) and a flat DTM, as files."""
    xyz, cid, pid, prims, _ = mr.scene(**scene)
    shape = np.array([{p.primitive_id: p.roof_shape for p in prims}[i] for i in pid], np.uint8)
    cloud = PointCloud(xyz, extra={"cluster_id": cid, "primitive_id": pid, "roof_shape": shape})
    points = write_point_cloud(str(folder / "labelled.laz"), cloud)
    dtm = write_raster(str(folder / "dtm.tif"), mr.flat_dtm())
    return points, dtm, prims


@pytest.fixture(scope="module")
def inputs(tmp_path_factory, model_roofs):
    return _labelled_inputs(model_roofs, tmp_path_factory.mktemp("models_in"),
                            names=("gable", "stepped_flat", "dome"))


def _layer(path):
    from qgis.core import QgsVectorLayer
    layer = QgsVectorLayer(path, "out", "ogr")
    assert layer.isValid(), path
    return layer


def test_build_models_writes_solids_roofs_footprints_and_files(roofrecon_provider, inputs, tmp_path):
    import processing

    from roofrecon.qgis_compat import WKB_SOLID

    points, dtm, _ = inputs
    result = processing.run("roofrecon:buildmodels", {
        "POINTS": points, "CRS": "EPSG:2154", "DTM": dtm,
        "ROOFS": str(tmp_path / "roofs.gpkg"), "BUILDINGS": str(tmp_path / "buildings.gpkg"),
        "FOOTPRINTS": str(tmp_path / "footprints.gpkg"), "CITYJSON": str(tmp_path / "b.city.json"),
        "OBJ": str(tmp_path / "b.obj")})
    buildings = _layer(result["BUILDINGS"])
    rows = list(buildings.getFeatures())
    assert len(rows) == 3
    assert {f["status"] for f in rows} == {"ok"}
    for f in rows:
        g = f.geometry()
        assert g.constGet().is3D() and g.wkbType() == WKB_SOLID
        assert f["height_m"] > 3
    roofs = _layer(result["ROOFS"])
    assert roofs.featureCount() == 5  # 2 gable planes, 2 flat levels, 1 dome
    assert {f["shape"] for f in roofs.getFeatures()} == {"sloped", "flat", "spherical"}
    assert _layer(result["FOOTPRINTS"]).featureCount() == 3
    doc = json.loads(Path(result["CITYJSON"]).read_text())
    assert doc["metadata"]["referenceSystem"].endswith("/2154")
    assert Path(result["OBJ"]).read_text().count("g building_") == 3


def test_cityjson_of_every_roof_kind_passes_the_official_validator(roofrecon_provider, model_roofs, cjval,
                                                                   tmp_path):
    """Gable, hip, stepped flat, vault, dome and a courtyard (a hole: an inner ring) through buildmodels."""
    import processing

    points, dtm, _ = _labelled_inputs(model_roofs, tmp_path)  # every kind of model roof
    result = processing.run("roofrecon:buildmodels", {
        "POINTS": points, "CRS": "EPSG:2154", "DTM": dtm, "ROOFS": "memory:", "BUILDINGS": "memory:",
        "FOOTPRINTS": "memory:", "CITYJSON": str(tmp_path / "b.city.json")})
    doc = json.loads(Path(result["CITYJSON"]).read_text())
    assert len(doc["CityObjects"]) == 6
    lod22 = [obj["geometry"][-1] for obj in doc["CityObjects"].values()]
    assert any(len(surface) > 1 for g in lod22 for surface in g["boundaries"][0]), "the courtyard has no hole"
    report = cjval(result["CITYJSON"])
    assert report.valid and report.warnings == [], report


def test_build_models_reads_the_primitives_layer(roofrecon_provider, inputs, tmp_path):
    import processing
    from qgis.core import QgsFeature, QgsField, QgsVectorLayer
    from qgis.PyQt.QtCore import QVariant

    from roofrecon.core.primitives.records import primitive_record

    points, dtm, prims = inputs
    records = [primitive_record(p) for p in prims]
    layer = QgsVectorLayer("None", "primitives", "memory")
    names = list(records[0])
    kinds = {int: QVariant.Int, float: QVariant.Double, str: QVariant.String}
    layer.dataProvider().addAttributes([QgsField(n, kinds[type(records[0][n])]) for n in names])
    layer.updateFields()
    for rec in records:
        feature = QgsFeature(layer.fields())
        feature.setAttributes([rec.get(n) for n in names])
        layer.dataProvider().addFeature(feature)
    result = processing.run("roofrecon:buildmodels", {
        "POINTS": points, "CRS": "EPSG:2154", "DTM": dtm, "PRIMITIVES": layer,
        "ROOFS": "memory:", "BUILDINGS": "memory:", "FOOTPRINTS": "memory:"})
    roofs = result["ROOFS"]
    by_id = {p.primitive_id: p for p in prims}
    for f in roofs.getFeatures():  # the layer's exact primitives were used, not a refit
        assert json.loads(f["params"]) == json.loads(primitive_record(by_id[f["primitive_id"]])["params"])


def test_points_without_labels_are_refused(roofrecon_provider, model_roofs, tmp_path):
    import processing
    from qgis.core import QgsProcessingException

    cloud = PointCloud(np.random.default_rng(0).random((50, 3)))
    points = write_point_cloud(str(tmp_path / "raw.laz"), cloud)
    dtm = write_raster(str(tmp_path / "dtm.tif"), model_roofs.flat_dtm())
    with pytest.raises(QgsProcessingException, match="cluster_id"):
        processing.run("roofrecon:buildmodels", {"POINTS": points, "CRS": "EPSG:2154", "DTM": dtm,
                                                 "ROOFS": "memory:", "BUILDINGS": "memory:",
                                                 "FOOTPRINTS": "memory:"})


def test_outputs_loaded_into_the_project_are_styled(roofrecon_provider, inputs, tmp_path):
    import processing
    from qgis.core import QgsProcessingContext, QgsProcessingOutputLayerDefinition, QgsProject

    points, dtm, _ = inputs
    project = QgsProject.instance()
    context = QgsProcessingContext()
    context.setProject(project)
    result = processing.run("roofrecon:buildmodels", {
        "POINTS": points, "CRS": "EPSG:2154", "DTM": dtm,
        "ROOFS": QgsProcessingOutputLayerDefinition(str(tmp_path / "roofs.gpkg"), project),
        "BUILDINGS": QgsProcessingOutputLayerDefinition(str(tmp_path / "buildings.gpkg"), project),
        "FOOTPRINTS": "memory:"}, context=context)
    for key in ("ROOFS", "BUILDINGS"):
        assert context.willLoadLayerOnCompletion(result[key])
        assert context.layerToLoadOnCompletionDetails(result[key]).postProcessor() is not None


def test_outlines_replace_the_traced_footprints(roofrecon_provider, inputs, tmp_path):
    import processing
    from qgis.core import QgsFeature, QgsGeometry, QgsVectorLayer

    points, dtm, _ = inputs
    layer = QgsVectorLayer("Polygon?crs=EPSG:2154", "outlines", "memory")
    for wkt in ("POLYGON((-0.2 -0.2, 12.2 -0.2, 12.2 8.2, -0.2 8.2, -0.2 -0.2))",
                "POLYGON((200 200, 210 200, 210 210, 200 210, 200 200))"):     # no points inside
        feature = QgsFeature()
        feature.setGeometry(QgsGeometry.fromWkt(wkt))
        layer.dataProvider().addFeature(feature)
    result = processing.run("roofrecon:buildmodels", {
        "POINTS": points, "CRS": "EPSG:2154", "DTM": dtm, "OUTLINES": layer,
        "ROOFS": "memory:", "BUILDINGS": "memory:", "FOOTPRINTS": "memory:"})
    rows = {f["building_id"]: f for f in result["BUILDINGS"].getFeatures()}
    assert len(rows) == 4 and rows[3]["status"] == "failed"
    footprint = {f["building_id"]: f for f in result["FOOTPRINTS"].getFeatures()}[0]
    assert footprint.geometry().area() == pytest.approx(12.4 * 8.4)


def _closed(patches) -> bool:
    """Every edge of the faces is shared by exactly two faces (a watertight solid)."""
    from collections import Counter

    edges = Counter()
    for patch in patches:
        ring = patch.exteriorRing()
        pts = [(round(ring.xAt(i), 6), round(ring.yAt(i), 6), round(ring.zAt(i), 6)) for i in range(ring.numPoints())]
        edges.update(frozenset(e) for e in zip(pts[:-1], pts[1:]) if e[0] != e[1])
    return all(n == 2 for n in edges.values())


def _buildings_gpkg(inputs, tmp_path):
    """The BUILDINGS GeoPackage of 'Build 3D models' on the module's labelled points: (path, layer)."""
    import processing

    points, dtm, _ = inputs
    result = processing.run("roofrecon:buildmodels", {
        "POINTS": points, "CRS": "EPSG:2154", "DTM": dtm, "ROOFS": "memory:",
        "BUILDINGS": str(tmp_path / "buildings.gpkg"), "FOOTPRINTS": "memory:"})
    return result["BUILDINGS"], _layer(result["BUILDINGS"])


@pytest.mark.skipif(not HAS_POLYHEDRAL_SURFACE, reason="QgsPolyhedralSurface exists from QGIS 3.40")
def test_buildings_are_polyhedral_surfaces_where_qgis_has_them(roofrecon_provider, inputs, tmp_path):
    """3.40+: each solid is one closed PolyhedralSurfaceZ, in a GeoPackage, and rasterizes as before."""
    import processing
    from qgis.core import QgsWkbTypes

    from roofrecon.core.raster import read_raster

    path, buildings = _buildings_gpkg(inputs, tmp_path)
    assert QgsWkbTypes.displayString(buildings.wkbType()) == "PolyhedralSurfaceZ"
    for f in buildings.getFeatures():
        patches = solid_patches(f.geometry().constGet())
        assert len(patches) >= 5 and _closed(patches)
    raster = processing.run("roofrecon:rasterizemodels", {
        "BUILDINGS": path, "REFERENCE": inputs[1],
        "OUTPUT_DSM": str(tmp_path / "dsm.tif"), "OUTPUT_MASK": str(tmp_path / "mask.tif")})
    assert (read_raster(raster["OUTPUT_MASK"]).array > 0).sum() > 100


@pytest.mark.skipif(HAS_POLYHEDRAL_SURFACE, reason="before QGIS 3.40 solids are MultiPolygonZ")
def test_buildings_are_closed_multipolygons_before_polyhedral_surfaces(roofrecon_provider, inputs, tmp_path):
    from qgis.core import QgsWkbTypes

    _, buildings = _buildings_gpkg(inputs, tmp_path)
    assert QgsWkbTypes.displayString(buildings.wkbType()) == "MultiPolygonZ"
    assert all(_closed(solid_patches(f.geometry().constGet())) for f in buildings.getFeatures())
