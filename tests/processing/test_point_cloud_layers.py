"""Point cloud layers in (issue 21, part 1): POINTS is a point cloud layer list where QGIS opens point cloud
files (PDAL or COPC), a file box elsewhere, and takes a file path everywhere; a layer's file is read with
laspy; EPT, .vpc and URLs are refused by name; the labelled points are loaded styled by roof shape where
QGIS can open LAZ, and the log says where they are elsewhere.

The shipped model and batch runs over files are in test_reconstruct.py and test_preparation.py; on QGIS
3.40 they go through the layer parameter."""
from __future__ import annotations

import struct

import numpy as np
import pytest
from qgis.core import QgsProcessingContext, QgsProcessingException, QgsProcessingFeedback, QgsProject

from roofrecon.core.io.point_cloud_io import read_point_cloud, write_point_cloud
from roofrecon.core.point_cloud import CLUSTER_ID, PointCloud
from roofrecon.qgis_compat import QGIS_VERSION_INT, can_open_point_cloud_files, has_copc_provider, has_las_provider

UTM11N_EPSG = 32611
ROOF_SIDE_M = 12.0
ROOF_POINTS = 600
POINT_READERS = ("groundfilter", "extractbuildings", "smoothroofs", "segmentroofshapes", "fitprimitives",
                 "buildmodels", "reconstruct")


def _utm_wkt():
    from qgis.core import QgsCoordinateReferenceSystem
    return QgsCoordinateReferenceSystem(f"EPSG:{UTM11N_EPSG}").toWkt()


@pytest.fixture
def roof_laz(tmp_path, qgis_app):
    """One flat 12 m roof (cluster 0) as a plain LAZ in UTM 11N."""
    rng = np.random.default_rng(3)
    xyz = np.column_stack([478000 + rng.random(ROOF_POINTS) * ROOF_SIDE_M,
                           3638000 + rng.random(ROOF_POINTS) * ROOF_SIDE_M, 10 + rng.random(ROOF_POINTS) * 0.05])
    cloud = PointCloud(xyz, crs_wkt=_utm_wkt(), extra={CLUSTER_ID: np.zeros(ROOF_POINTS, np.int32)})
    return write_point_cloud(str(tmp_path / "roof.laz"), cloud)


def write_copc(laz_path: str, copc_path: str) -> str:
    """The LAZ as a one-node COPC file (laspy and PDAL write no COPC here): a copc info VLR first, the LAZ
    chunk as the root node, and a hierarchy EVLR naming it. laspy's CopcReader reads it back."""
    import laspy
    from laspy.vlrs.vlrlist import VLRList

    las = laspy.read(laz_path)
    las.vlrs.insert(0, laspy.VLR("copc", 1, "copc info", bytes(160)))
    las.evlrs = VLRList([laspy.VLR("copc", 1000, "EPT hierarchy", bytes(32))])
    las.write(copc_path)
    with open(copc_path, "r+b") as f:  # fill in the offsets, known only once written
        head = f.read(375)
        header_size, point_offset = struct.unpack_from("<HI", head, 94)
        evlr_start = struct.unpack_from("<Q", head, 235)[0]
        f.seek(point_offset)
        chunk_table = struct.unpack("<q", f.read(8))[0]
        lo, hi = las.header.mins, las.header.maxs
        half = float((hi - lo).max()) / 2 + 1.0
        f.seek(header_size + 54)  # the first VLR's data
        f.write(struct.pack("<5d2Q2d11Q", *((lo + hi) / 2), half, 2 * half / 128, evlr_start + 60, 32,
                            0.0, 0.0, *[0] * 11))
        f.seek(evlr_start + 60)
        f.write(struct.pack("<4iQii", 0, 0, 0, 0, point_offset + 8, chunk_table - point_offset - 8, len(las.points)))
    return copc_path


class RecordingFeedback(QgsProcessingFeedback):
    def __init__(self):
        super().__init__()
        self.infos = []

    def pushInfo(self, info):  # noqa: N802 (QGIS API)
        self.infos.append(info)
        super().pushInfo(info)


def _context():
    context = QgsProcessingContext()
    context.setProject(QgsProject.instance())
    return context


def _run(alg, params, context=None, feedback=None):
    import processing
    return processing.run(alg, params, context=context or _context(), feedback=feedback or QgsProcessingFeedback())


def test_points_is_a_layer_list_where_qgis_opens_point_cloud_files(roofrecon_provider):
    """Same name POINTS on every build; a layer list where PDAL or COPC exist (3.40), a file box on 3.22."""
    from qgis.core import QgsApplication

    expected = "pointcloud" if can_open_point_cloud_files() else "file"
    for alg_id in POINT_READERS:
        alg = QgsApplication.processingRegistry().algorithmById(f"roofrecon:{alg_id}")
        assert alg.parameterDefinition("POINTS").type() == expected, alg_id


def test_layer_parameter_takes_a_laz_qgis_cannot_open(roofrecon_provider, roof_laz):
    """QGIS's own point cloud layer check refuses a LAZ where no provider opens it (3.22 here; 3.40 without
    PDAL): ours takes it, as a path or a model's static value, and still needs a value when required."""
    from qgis.core import QgsProcessingParameterPointCloudLayer, QgsProperty

    from roofrecon.processing.common import PointCloudLayerOrFile

    context = _context()
    if not has_las_provider():
        assert not QgsProcessingParameterPointCloudLayer("POINTS").checkValueIsAcceptable(roof_laz, context)
    ours = PointCloudLayerOrFile("POINTS", "points")
    assert ours.checkValueIsAcceptable(roof_laz, context)
    assert ours.checkValueIsAcceptable(QgsProperty.fromValue(roof_laz), context)
    assert not ours.checkValueIsAcceptable("", context)
    copy = ours.clone()
    assert isinstance(copy, PointCloudLayerOrFile) and copy.checkValueIsAcceptable(roof_laz, context)


def _layer_parameter_smoothing():
    """'Smooth and fill roofs' with the layer parameter whatever the build (3.22 gets a file box): the
    algorithm as QGIS 3.40 has it, run here for real."""
    from roofrecon.processing import common
    from roofrecon.processing.smooth_fill import SmoothFillAlgorithm

    class LayerSmoothing(SmoothFillAlgorithm):
        def initAlgorithm(self, config=None):  # noqa: N802 (QGIS API)
            super().initAlgorithm(config)
            self.removeParameter(common.POINTS)
            self.addParameter(common.PointCloudLayerOrFile(common.POINTS, "Building points"))

    return LayerSmoothing()


def test_layer_parameter_reads_a_laz_path_in_single_and_batch_runs(roofrecon_provider, roof_laz, tmp_path):
    """processing.run and batch mode (one run per file) hand the layer parameter a path; it must be read."""
    alg = _layer_parameter_smoothing()
    for k in range(2):
        out = _run(alg, {"POINTS": roof_laz, "OUTPUT_POINTS": str(tmp_path / f"smooth{k}.laz")})["OUTPUT_POINTS"]
        assert len(read_point_cloud(out)) >= ROOF_POINTS


@pytest.mark.parametrize("name, content, phrase", [
    ("ept.json", '{"dataType": "laszip"}', "Entwine (EPT)"),
    ("tiles.vpc", '{"type": "FeatureCollection", "features": []}', "roofrecon:reconstructtiles"),
    ("https://example.com/roofs.copc.laz", None, "not a local file"),
    ("missing.laz", None, "not found"),
])
@pytest.mark.parametrize("layer_parameter", [False, True], ids=["as_built", "layer_parameter"])
def test_unreadable_sources_are_refused_by_name_before_any_work(roofrecon_provider, tmp_path, name, content,
                                                                 phrase, layer_parameter):
    source = name if "://" in name else str(tmp_path / name)
    if content is not None:
        (tmp_path / name).write_text(content)
    alg = _layer_parameter_smoothing() if layer_parameter else "roofrecon:smoothroofs"
    out = tmp_path / "out.laz"
    with pytest.raises(QgsProcessingException, match=phrase.replace("(", r"\(").replace(")", r"\)")):
        _run(alg, {"POINTS": source, "OUTPUT_POINTS": str(out)})
    assert not out.exists()


def test_labelled_points_are_loaded_styled_or_their_path_said_once(roofrecon_provider, roof_laz, tmp_path):
    from qgis.core import QgsProcessingMultiStepFeedback, QgsProcessingUtils

    from roofrecon.processing.layers import StylePointsByShape

    context, feedback = _context(), RecordingFeedback()
    out = _run("roofrecon:segmentroofshapes", {"POINTS": roof_laz, "OUTPUT_POINTS": str(tmp_path / "shapes.laz")},
               context, feedback)["OUTPUT_POINTS"]
    said = [line for line in feedback.infos if "cannot open LAZ" in line]
    if has_las_provider():
        assert context.willLoadLayerOnCompletion(out) and not said
        details = context.layerToLoadOnCompletionDetails(out)
        assert details.layerTypeHint == QgsProcessingUtils.LayerHint.PointCloud
        assert isinstance(details.postProcessor(), StylePointsByShape)
    else:
        assert not context.willLoadLayerOnCompletion(out)
        assert len(said) == 1 and out in said[0]
    # a model's step (multi-step feedback): its points are intermediate or the model's, so neither
    context, feedback = _context(), RecordingFeedback()
    out = _run("roofrecon:segmentroofshapes", {"POINTS": roof_laz, "OUTPUT_POINTS": str(tmp_path / "step.laz")},
               context, QgsProcessingMultiStepFeedback(1, feedback))["OUTPUT_POINTS"]
    assert not context.willLoadLayerOnCompletion(out)
    assert not [line for line in feedback.infos if "cannot open LAZ" in line]


def test_point_renderer_colours_roof_shapes_as_the_paper(qgis_app):
    from roofrecon.processing.layers import SHAPE_COLOURS, shape_point_renderer

    renderer = shape_point_renderer()
    assert renderer.attribute() == "roof_shape"
    assert {c.value(): c.color().name() for c in renderer.categories()} == SHAPE_COLOURS


def test_copc_writer_gives_a_file_laspy_reads_as_copc(roof_laz, tmp_path):
    import laspy

    copc = write_copc(roof_laz, str(tmp_path / "roof.copc.laz"))
    with laspy.CopcReader.open(copc) as reader:
        points = reader.query()
    assert len(points) == ROOF_POINTS and CLUSTER_ID in points.point_format.extra_dimension_names
    assert np.allclose(np.sort(points.x), np.sort(laspy.read(roof_laz).x))


@pytest.mark.qgis340
@pytest.mark.skipif(QGIS_VERSION_INT < 34000, reason="the native COPC provider: QGIS 3.40 (Debian 13)")
def test_loaded_copc_layer_is_picked_by_the_algorithm(roofrecon_provider, roof_laz, tmp_path):
    """The target of issue 21 part 1: a COPC layer of the project, given as the layer itself, its id or its
    name, is read by the algorithm; a plain LAZ path still works beside it (no PDAL on Debian 13)."""
    from qgis.core import QgsApplication, QgsPointCloudLayer

    from roofrecon.processing.layers import StylePointsByShape

    if not has_copc_provider():
        pytest.skip("this QGIS has no 'copc' provider")
    assert QgsApplication.processingRegistry().algorithmById(
        "roofrecon:smoothroofs").parameterDefinition("POINTS").type() == "pointcloud"
    copc = write_copc(roof_laz, str(tmp_path / "roof.copc.laz"))
    layer = QgsPointCloudLayer(copc, "copc roofs", "copc")
    assert layer.isValid(), layer.error().summary()
    assert layer.pointCount() == ROOF_POINTS
    QgsProject.instance().addMapLayer(layer)
    try:
        for k, value in enumerate((layer, layer.id(), layer.name(), roof_laz)):
            out = _run("roofrecon:smoothroofs", {"POINTS": value, "OUTPUT_POINTS": str(tmp_path / f"s{k}.laz")})
            smoothed = read_point_cloud(out["OUTPUT_POINTS"])
            assert len(smoothed) >= ROOF_POINTS and np.all(smoothed.extra[CLUSTER_ID] == 0), value
        # the classified renderer on a real point cloud layer with roof_shape (here: cluster_id's values)
        shapes = tmp_path / "shapes.laz"
        cloud = read_point_cloud(roof_laz)
        write_point_cloud(str(shapes), cloud.with_dimension("roof_shape", np.arange(ROOF_POINTS, dtype=np.uint8) % 4))
        shaped = QgsPointCloudLayer(write_copc(str(shapes), str(tmp_path / "shapes.copc.laz")), "shapes", "copc")
        assert shaped.isValid()
        StylePointsByShape.create().postProcessLayer(shaped, _context(), QgsProcessingFeedback())
        assert shaped.renderer().type() == "classified" and shaped.renderer().attribute() == "roof_shape"
    finally:
        QgsProject.instance().removeMapLayer(layer.id())
