"""'Rasterize building models' and 'Evaluate reconstruction' through processing.run and the modeler."""
from __future__ import annotations

import json

import numpy as np
import pytest
from affine import Affine

from roofrecon.core.raster import Raster, read_raster, write_raster

CELL = 0.5
X0, Y1 = 478000.0, 3638040.0          # UTM offsets: 40 x 40 m tile, 80 x 80 cells
GRID = Affine(CELL, 0.0, X0, 0.0, -CELL, Y1)
SHAPE = (80, 80)
GROUND = 20.0
BOXES = {1: (5.0, 5.0, 15.0, 13.0, 8.0), 2: (22.0, 20.0, 34.0, 30.0, 12.0)}   # x0, y0, x1, y1, height (m)


def solid_wkt(x0, y0, x1, y1, height, dx=0.0):
    """A flat-roofed box as MultiPolygonZ faces (roof, four walls, floor), local metres + offset."""
    x0, x1 = X0 + x0 + dx, X0 + x1 + dx
    y0, y1 = Y1 - 40.0 + y0, Y1 - 40.0 + y1
    top, low = GROUND + height, GROUND
    corners = [(x0, y0), (x1, y0), (x1, y1), (x0, y1)]

    def ring(points):
        points = list(points) + [points[0]]
        return "((" + ",".join(f"{x} {y} {z}" for x, y, z in points) + "))"

    faces = [ring([(x, y, top) for x, y in corners]), ring([(x, y, low) for x, y in corners[::-1]])]
    for (ax, ay), (bx, by) in zip(corners, corners[1:] + corners[:1]):
        faces.append(ring([(ax, ay, low), (bx, by, low), (bx, by, top), (ax, ay, top)]))
    return "MULTIPOLYGON Z (" + ",".join(faces) + ")"


def buildings_layer(dx=0.0, only=None, ids=None):
    """The boxes as a memory layer; `ids` renames them ({box: building_id}), e.g. from 0 as
    'Build building models' numbers them."""
    from qgis.core import QgsFeature, QgsGeometry, QgsVectorLayer

    layer = QgsVectorLayer("MultiPolygonZ?crs=EPSG:32611&field=building_id:integer", "buildings", "memory")
    features = []
    for building, box in BOXES.items():
        if only is not None and building not in only:
            continue
        f = QgsFeature(layer.fields())
        f.setGeometry(QgsGeometry.fromWkt(solid_wkt(*box, dx=dx)))
        f.setAttributes([building if ids is None else ids[building]])
        features.append(f)
    layer.dataProvider().addFeatures(features)
    return layer


@pytest.fixture(scope="module")
def reference(tmp_path_factory):
    """Reference DSM/DTM/mask GeoTIFFs of the two boxes, made by hand cell by cell."""
    from qgis.core import QgsCoordinateReferenceSystem

    crs = QgsCoordinateReferenceSystem("EPSG:32611").toWkt()
    folder = tmp_path_factory.mktemp("reference")
    dtm = np.full(SHAPE, GROUND, np.float32)
    mask = np.zeros(SHAPE, np.uint8)
    dsm = dtm.copy()
    for x0, y0, x1, y1, h in BOXES.values():
        rows = slice(int((40.0 - y1) / CELL), int((40.0 - y0) / CELL))
        cols = slice(int(x0 / CELL), int(x1 / CELL))
        mask[rows, cols] = 1
        dsm[rows, cols] = GROUND + h
    paths = {}
    for name, array, nodata in (("dsm", dsm, -9999.0), ("dtm", dtm, -9999.0), ("mask", mask, None)):
        paths[name] = write_raster(str(folder / f"{name}.tif"), Raster(array, GRID, crs, nodata))
    return paths


def test_rasterize_models_renders_the_boxes_on_the_reference_grid(roofrecon_provider, reference, tmp_path):
    import processing

    result = processing.run("roofrecon:rasterizemodels", {
        "BUILDINGS": buildings_layer(), "REFERENCE": reference["dsm"], "DTM": reference["dtm"],
        "OUTPUT_DSM": str(tmp_path / "dsm.tif"), "OUTPUT_MASK": str(tmp_path / "mask.tif"),
        "OUTPUT_IDS": str(tmp_path / "ids.tif")})
    dsm, mask, ids = (read_raster(result[k]) for k in ("OUTPUT_DSM", "OUTPUT_MASK", "OUTPUT_IDS"))
    ref_dsm, ref_mask = read_raster(reference["dsm"]), read_raster(reference["mask"])
    assert dsm.transform == GRID and dsm.crs_wkt
    np.testing.assert_array_equal(mask.array, ref_mask.array)
    np.testing.assert_allclose(dsm.array, ref_dsm.array)
    assert (ids.array == 1).sum() == 20 * 16 and (ids.array == 2).sum() == 24 * 20


def test_evaluate_models_perfect_shifted_and_aligned(roofrecon_provider, reference, tmp_path):
    import processing
    from qgis.core import QgsProcessingContext, QgsProcessingOutputHtml, QgsApplication

    alg = QgsApplication.processingRegistry().algorithmById("roofrecon:evaluate")
    assert isinstance(alg.outputDefinition("OUTPUT_HTML"), QgsProcessingOutputHtml)
    base = {"REFERENCE_DSM": reference["dsm"], "REFERENCE_DTM": reference["dtm"],
            "REFERENCE_MASK": reference["mask"], "OUTPUT_TABLE": "memory:"}
    context = QgsProcessingContext()
    perfect = processing.run("roofrecon:evaluate", dict(base, BUILDINGS=buildings_layer(),
                             OUTPUT_JSON=str(tmp_path / "s.json"), OUTPUT_HTML=str(tmp_path / "r.html")),
                             context=context)
    for key in ("COMP_2D", "CORR_2D", "IOU_2D", "COMP_3D", "CORR_3D", "IOU_3D"):
        assert perfect[key] == pytest.approx(1.0), key
    assert perfect["N_MATCHED"] == 2
    scores = json.load(open(perfect["OUTPUT_JSON"]))
    assert scores["iou_3d"] == pytest.approx(1.0) and len(scores["per_building"]) == 2
    assert "data:image/png;base64" in open(perfect["OUTPUT_HTML"]).read()
    table = perfect["OUTPUT_TABLE"]   # processing.run hands back the memory layer itself
    assert table.featureCount() == 3 and table.fields().indexOf("iou_3d") >= 0

    # Both boxes 1 m east: box 1 is 20 cols x 16 rows, box 2 24 x 20; each loses 2 columns.
    moved = processing.run("roofrecon:evaluate", dict(base, BUILDINGS=buildings_layer(dx=1.0),
                           OUTPUT_HTML=str(tmp_path / "m.html")))
    tp, fn = 18 * 16 + 22 * 20, 2 * 16 + 2 * 20
    assert moved["IOU_2D"] == pytest.approx(tp / (tp + 2 * fn))
    assert moved["COMP_2D"] == pytest.approx(tp / (tp + fn))
    rows = {(f["scope"], f["ref_building"]): f for f in moved["OUTPUT_TABLE"].getFeatures()}
    assert rows[("all", 0)]["fn_area_m2"] == pytest.approx(fn * CELL * CELL)
    assert rows[("all", 0)]["iou_2d"] == pytest.approx(moved["IOU_2D"])
    assert sorted(rows[("building", b)]["iou_2d"] for b in (1, 2)) == pytest.approx([18 / 22, 22 / 26])
    vol_tp, vol_fn = 18 * 16 * 8 + 22 * 20 * 12, 2 * 16 * 8 + 2 * 20 * 12
    assert moved["IOU_3D"] == pytest.approx(vol_tp / (vol_tp + 2 * vol_fn))

    aligned = processing.run("roofrecon:evaluate", dict(base, BUILDINGS=buildings_layer(dx=1.0), ALIGN=True,
                             OUTPUT_JSON=str(tmp_path / "a.json"), OUTPUT_HTML=str(tmp_path / "a.html")))
    assert aligned["IOU_2D"] == pytest.approx(1.0) and aligned["IOU_3D"] == pytest.approx(1.0)
    assert json.load(open(aligned["OUTPUT_JSON"]))["shift_m"][:2] == pytest.approx([-1.0, 0.0])


@pytest.mark.parametrize("ids", [{1: 0, 2: 1}, {1: 0, 2: 57}, {1: 31, 2: 4}])
def test_evaluate_matches_every_building_whatever_its_id(roofrecon_provider, reference, tmp_path, ids):
    # Building 0 was dropped: the id raster used 0 for "no building".
    import processing

    result = processing.run("roofrecon:evaluate", {
        "BUILDINGS": buildings_layer(ids=ids), "REFERENCE_DSM": reference["dsm"],
        "REFERENCE_DTM": reference["dtm"], "REFERENCE_MASK": reference["mask"], "OUTPUT_TABLE": "memory:",
        "OUTPUT_HTML": str(tmp_path / "r.html")})
    assert result["N_MATCHED"] == 2 and result["IOU_2D"] == pytest.approx(1.0)
    tested = {f["test_building"] for f in result["OUTPUT_TABLE"].getFeatures() if f["scope"] == "building"}
    assert len(tested) == 2
    rendered = processing.run("roofrecon:rasterizemodels", {
        "BUILDINGS": buildings_layer(ids=ids), "REFERENCE": reference["dsm"],
        "OUTPUT_DSM": str(tmp_path / "dsm.tif"), "OUTPUT_MASK": str(tmp_path / "mask.tif"),
        "OUTPUT_IDS": str(tmp_path / "ids.tif")})
    raster = read_raster(rendered["OUTPUT_IDS"])
    assert (raster.array == ids[1]).sum() == 20 * 16 and (raster.array == ids[2]).sum() == 24 * 20
    assert raster.nodata == -1 and (raster.array == -1).sum() == 80 * 80 - 20 * 16 - 24 * 20


def test_evaluate_test_rasters_with_roof_shape_points(roofrecon_provider, reference, tmp_path):
    import processing

    from roofrecon.core.point_cloud import PointCloud
    from roofrecon.core.io.point_cloud_io import write_point_cloud

    dsm = read_raster(reference["dsm"])
    higher = Raster(dsm.array + 2.0 * (read_raster(reference["mask"]).array > 0), GRID, dsm.crs_wkt, -9999.0)
    test_dsm = write_raster(str(tmp_path / "test_dsm.tif"), higher)
    xyz = np.column_stack([np.full(6, X0 + 10), np.full(6, Y1 - 30), np.full(6, 28.0)])
    cloud = PointCloud(xyz, extra={"truth_roof_shape": np.array([0, 0, 1, 1, 2, 3], np.uint8),
                                   "roof_shape": np.array([0, 1, 1, 1, 2, 2], np.uint8)}, crs_wkt=dsm.crs_wkt)
    points = write_point_cloud(str(tmp_path / "labels.laz"), cloud)
    result = processing.run("roofrecon:evaluate", {
        "REFERENCE_DSM": reference["dsm"], "REFERENCE_DTM": reference["dtm"],
        "REFERENCE_MASK": reference["mask"], "TEST_DSM": test_dsm, "POINTS": points,
        "OUTPUT_TABLE": "memory:", "OUTPUT_JSON": str(tmp_path / "t.json"),
        "OUTPUT_HTML": str(tmp_path / "t.html")})
    # No test mask: cells more than 2 m above the DTM, i.e. both roofs exactly. Roofs 2 m too high.
    assert result["IOU_2D"] == pytest.approx(1.0)
    assert result["HEIGHT_ERROR_68_M"] == pytest.approx(2.0)
    vol_ref = 20 * 16 * 8 + 24 * 20 * 12
    assert result["CORR_3D"] == pytest.approx(vol_ref / (vol_ref + 2 * (20 * 16 + 24 * 20)))
    scores = json.load(open(result["OUTPUT_JSON"]))
    assert scores["shape_accuracy"] == pytest.approx(4 / 6)
    assert scores["confusion"][3][2] == 1


def test_evaluate_without_a_test_is_refused(roofrecon_provider, reference, tmp_path):
    import processing
    from qgis.core import QgsProcessingException

    with pytest.raises(QgsProcessingException):
        processing.run("roofrecon:evaluate", {
            "REFERENCE_DSM": reference["dsm"], "REFERENCE_DTM": reference["dtm"],
            "REFERENCE_MASK": reference["mask"], "OUTPUT_TABLE": "memory:",
            "OUTPUT_HTML": str(tmp_path / "x.html")})
    assert not (tmp_path / "x.html").exists()


def test_rasterize_then_evaluate_chain_in_the_graphical_modeler(roofrecon_provider, reference, tmp_path):
    import processing
    from qgis.core import (
        QgsProcessingModelAlgorithm,
        QgsProcessingModelChildAlgorithm,
        QgsProcessingModelChildParameterSource as Source,
        QgsProcessingModelOutput,
        QgsProcessingModelParameter,
        QgsProcessingParameterRasterLayer,
        QgsProcessingParameterVectorLayer,
    )

    model = QgsProcessingModelAlgorithm("evaluate models", "tests")
    model.addModelParameter(QgsProcessingParameterVectorLayer("buildings", "buildings"),
                            QgsProcessingModelParameter("buildings"))
    for name in ("dsm", "dtm", "mask"):
        model.addModelParameter(QgsProcessingParameterRasterLayer(name, name), QgsProcessingModelParameter(name))
    rasterize = QgsProcessingModelChildAlgorithm("roofrecon:rasterizemodels")
    rasterize.setChildId("rasterize")
    rasterize.addParameterSources("BUILDINGS", [Source.fromModelParameter("buildings")])
    rasterize.addParameterSources("REFERENCE", [Source.fromModelParameter("dsm")])
    rasterize.addParameterSources("DTM", [Source.fromModelParameter("dtm")])
    model.addChildAlgorithm(rasterize)
    evaluate = QgsProcessingModelChildAlgorithm("roofrecon:evaluate")
    evaluate.setChildId("evaluate")
    for param, source in (("REFERENCE_DSM", "dsm"), ("REFERENCE_DTM", "dtm"), ("REFERENCE_MASK", "mask")):
        evaluate.addParameterSources(param, [Source.fromModelParameter(source)])
    evaluate.addParameterSources("TEST_DSM", [Source.fromChildOutput("rasterize", "OUTPUT_DSM")])
    evaluate.addParameterSources("TEST_MASK", [Source.fromChildOutput("rasterize", "OUTPUT_MASK")])
    report = QgsProcessingModelOutput("report", "report")
    report.setChildOutputName("OUTPUT_HTML")
    report.setChildId("evaluate")
    evaluate.setModelOutputs({"report": report})
    model.addChildAlgorithm(evaluate)
    # Only building 1 is modelled: building 2 is missed entirely.
    # The model's own output parameter: "evaluate:report" on QGIS 3.22, "report" on 3.40.
    (out,) = [d.name() for d in model.destinationParameterDefinitions()]
    result = processing.run(model, {"buildings": buildings_layer(only={1}), "dsm": reference["dsm"],
                                    "dtm": reference["dtm"], "mask": reference["mask"],
                                    out: str(tmp_path / "model.html")})
    html = open(result[out]).read()
    tp, fn = 20 * 16, 24 * 20
    assert f"<td>{tp / (tp + fn):.2f}</td>" in html and "2 / 1 / 1" in html   # ref / test / matched


def test_rasterize_polygonz_faces_without_an_id_field(roofrecon_provider, reference, tmp_path):
    import processing
    from qgis.core import QgsFeature, QgsGeometry, QgsVectorLayer

    layer = QgsVectorLayer("PolygonZ?crs=EPSG:32611&field=name:string", "roofs", "memory")
    f = QgsFeature(layer.fields())
    # A shed roof over x 2-10 m, y 2-10 m (local), rising from 25 m in the south to 29 m in the north.
    ring = [(2, 2, 25), (10, 2, 25), (10, 10, 29), (2, 10, 29), (2, 2, 25)]
    f.setGeometry(QgsGeometry.fromWkt("POLYGON Z ((" + ",".join(
        f"{X0 + x} {Y1 - 40 + y} {z}" for x, y, z in ring) + "))"))
    f.setAttributes(["shed"])
    layer.dataProvider().addFeatures([f])
    result = processing.run("roofrecon:rasterizemodels", {
        "BUILDINGS": layer, "REFERENCE": reference["dsm"], "OUTPUT_DSM": str(tmp_path / "dsm.tif"),
        "OUTPUT_MASK": str(tmp_path / "mask.tif")})
    dsm, mask = read_raster(result["OUTPUT_DSM"]), read_raster(result["OUTPUT_MASK"])
    assert mask.array.sum() == 16 * 16
    assert (~dsm.valid()).sum() == 80 * 80 - 16 * 16          # no DTM given: nodata elsewhere
    # Row 60's centre lies at local y = 40 - 60.5 * 0.5 = 9.75 m: z = 25 + 4 * (9.75 - 2) / 8.
    assert dsm.array[60, 10] == pytest.approx(25 + 4 * (40 - 60.5 * CELL - 2) / 8, abs=1e-4)


@pytest.mark.slow
def test_evaluate_through_qgis_process(qgis_process, reference, tmp_path):
    """Headless, as scripts/demo.py runs it: the reference against itself scores 1.0."""
    import subprocess

    exe, env = qgis_process
    html = tmp_path / "report.html"
    proc = subprocess.run([exe, "run", "roofrecon:evaluate", "--json", "--",
                           f"REFERENCE_DSM={reference['dsm']}", f"REFERENCE_DTM={reference['dtm']}",
                           f"REFERENCE_MASK={reference['mask']}", f"TEST_DSM={reference['dsm']}",
                           f"TEST_MASK={reference['mask']}", f"OUTPUT_TABLE={tmp_path / 'table.gpkg'}",
                           f"OUTPUT_JSON={tmp_path / 's.json'}", f"OUTPUT_HTML={html}"],
                          env=env, capture_output=True, text=True, timeout=600)
    assert proc.returncode == 0, proc.stdout[-2000:] + proc.stderr[-2000:]
    results = json.loads(proc.stdout[proc.stdout.index("{"):])["results"]
    assert results["IOU_3D"] == pytest.approx(1.0) and results["N_MATCHED"] == 2
    assert html.exists() and json.load(open(tmp_path / "s.json"))["iou_2d"] == pytest.approx(1.0)
