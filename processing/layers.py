"""Loading results into the project, styled: rasters in grey/terrain ramps, roofs and labelled points by
shape with the paper's colours (flat blue, sloped orange, cylindrical green, spherical red)."""
from __future__ import annotations

import os

from qgis.core import (
    QgsCategorizedSymbolRenderer,
    QgsFillSymbol,
    QgsPointCloudCategory,
    QgsPointCloudClassifiedRenderer,
    QgsProcessingContext,
    QgsProcessingLayerPostProcessorInterface,
    QgsProcessingMultiStepFeedback,
    QgsProcessingUtils,
    QgsProject,
    QgsRendererCategory,
    QgsSingleSymbolRenderer,
)
from qgis.PyQt.QtGui import QColor

from ..qgis_compat import altitude_clamping_absolute, has_las_provider

SHAPE_COLOURS = {0: "#1f77b4", 1: "#ff7f0e", 2: "#2ca02c", 3: "#d62728"}
SHAPE_NAMES = {0: "flat", 1: "sloped", 2: "cylindrical", 3: "spherical"}


def shape_renderer(field: str = "roof_shape") -> QgsCategorizedSymbolRenderer:
    """Polygons coloured by roof shape code with the paper's colours."""
    categories = []
    for code, colour in SHAPE_COLOURS.items():
        symbol = QgsFillSymbol.createSimple({"color": colour, "outline_color": "#333333",
                                             "outline_width": "0.2"})
        categories.append(QgsRendererCategory(code, symbol, SHAPE_NAMES[code]))
    return QgsCategorizedSymbolRenderer(field, categories)


def shape_point_renderer(attribute: str = "roof_shape") -> QgsPointCloudClassifiedRenderer:
    """Points coloured by their roof shape code with the paper's colours (others, e.g. 255: not drawn)."""
    renderer = QgsPointCloudClassifiedRenderer()  # 3.22 has no constructor arguments
    renderer.setAttribute(attribute)
    renderer.setCategories([QgsPointCloudCategory(code, QColor(colour), SHAPE_NAMES[code])
                            for code, colour in SHAPE_COLOURS.items()])
    return renderer


class _StyleByShapeField(QgsProcessingLayerPostProcessorInterface):
    """Post-processor that colours a loaded layer by its roof shape field, where the layer has it."""

    instances = []  # QGIS holds only a raw pointer: keep the Python objects alive

    def __init__(self, field="roof_shape"):
        super().__init__()
        self.field = field

    def postProcessLayer(self, layer, context, feedback):  # noqa: N802
        if layer is not None and self.has_field(layer):
            layer.setRenderer(self.renderer())
            layer.triggerRepaint()

    @classmethod
    def create(cls, field="roof_shape"):
        processor = cls(field)
        _StyleByShapeField.instances.append(processor)
        return processor


class StyleByShape(_StyleByShapeField):
    """Polygons (roof faces) coloured by their roof_shape field."""

    def has_field(self, layer):
        return layer.fields().indexOf(self.field) >= 0

    def renderer(self):
        return shape_renderer(self.field)


class StylePointsByShape(_StyleByShapeField):
    """A point cloud layer coloured by its roof_shape attribute."""

    def has_field(self, layer):
        return layer.attributes().indexOf(self.field) >= 0

    def renderer(self):
        return shape_point_renderer(self.field)


def load_labelled_points(context, feedback, path: str, name: str = "Labelled points"):
    """The labelled points added to the project when the run finishes, coloured by roof shape, where QGIS
    can open LAZ (pdal provider); elsewhere the log says where they are. A model's steps (run with the
    model's multi-step feedback) load nothing: their points are intermediate, or the model's to load."""
    if not path or isinstance(feedback, QgsProcessingMultiStepFeedback):
        return
    if not has_las_provider():  # we write plain LAZ; 'copc' alone (Debian 13's 3.40) cannot open it
        if feedback is not None:
            feedback.pushInfo(f"QGIS cannot open LAZ point clouds here (no PDAL provider): the labelled "
                              f"points are in {path}")
        return
    load_on_completion(context, path, name, StylePointsByShape.create(), QgsProcessingUtils.LayerHint.PointCloud)


def building_3d_renderer():
    """Solids drawn at their real heights in the 3D map view (faces already carry absolute z)."""
    from qgis._3d import QgsPhongMaterialSettings, QgsPolygon3DSymbol, QgsVectorLayer3DRenderer

    symbol = QgsPolygon3DSymbol()
    symbol.setAltitudeClamping(altitude_clamping_absolute())
    symbol.setExtrusionHeight(0.0)
    material = QgsPhongMaterialSettings()
    material.setDiffuse(QColor("#d9d2c5"))
    material.setAmbient(QColor("#6b645a"))
    if hasattr(symbol, "setMaterialSettings"):
        symbol.setMaterialSettings(material)
    else:  # 3.22
        symbol.setMaterial(material)
    return QgsVectorLayer3DRenderer(symbol)


class StyleBuildings3D(QgsProcessingLayerPostProcessorInterface):
    """Post-processor giving a building solids layer a 3D renderer (and a light 2D fill)."""

    instances = []

    def postProcessLayer(self, layer, context, feedback):  # noqa: N802
        if layer is None:
            return
        layer.setRenderer(QgsSingleSymbolRenderer(QgsFillSymbol.createSimple(
            {"color": "#d9d2c5", "outline_color": "#555555", "outline_width": "0.2"})))
        try:
            layer.setRenderer3D(building_3d_renderer())
        except ImportError:  # QGIS built without 3D
            if feedback is not None:
                feedback.pushInfo("QGIS has no 3D library: buildings shown in 2D only")
        layer.triggerRepaint()

    @classmethod
    def create(cls):
        processor = cls()
        cls.instances.append(processor)
        return processor


def style_model_outputs(context, results: dict):
    """Roofs coloured by shape, buildings with a 3D renderer, when QGIS loads them on completion."""
    for key, processor in (("ROOFS", StyleByShape.create), ("BUILDINGS", StyleBuildings3D.create)):
        dest = results.get(key)
        if dest and context.willLoadLayerOnCompletion(dest):
            context.layerToLoadOnCompletionDetails(dest).setPostProcessor(processor())


def load_on_completion(context, path: str, name: str, post_processor=None,
                       type_hint=QgsProcessingUtils.LayerHint.UnknownType):
    """Add a file an algorithm wrote (beyond its typed destinations) to the project when it finishes."""
    project = context.project() or QgsProject.instance()
    details = QgsProcessingContext.LayerDetails(name, project, name, type_hint)
    if post_processor is not None:
        details.setPostProcessor(post_processor)
    context.addLayerToLoadOnCompletion(path, details)


def load_scene_layers(context, paths: dict, crs_wkt: str = None):
    """The demo scene's rasters and truth outlines, plus the points where QGIS can read LAZ."""
    for key, title in (("truth_dtm", "Reference DTM"), ("truth_dsm", "Reference DSM"),
                       ("truth_mask", "Reference building mask"), ("building_mask", "Building mask"),
                       ("truth_buildings", "Reference buildings")):
        if key in paths and os.path.exists(paths[key]):
            load_on_completion(context, paths[key], title)
    if has_las_provider() and os.path.exists(paths.get("points", "")):
        load_on_completion(context, paths["points"], "Points")
