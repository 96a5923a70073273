"""Processing algorithm: Rasterize building models (solids -> DSM and building mask on a grid)."""
from __future__ import annotations

import numpy as np
from qgis.core import (
    Qgis,
    QgsCoordinateTransform,
    QgsFeatureRequest,
    QgsGeometry,
    QgsProcessingException,
    QgsProcessingFeatureSource,
    QgsProcessingParameterFeatureSource,
    QgsProcessingParameterField,
    QgsProcessingParameterRasterDestination,
    QgsProcessingParameterRasterLayer,
)

from . import common
from ..core.raster import Raster
from ..core.evaluation.rasterize import NO_BUILDING, rasterize_models, triangulate_faces
from ..qgis_compat import SOURCE_VECTOR_POLYGON, solid_patches

ID_FIELD = "ID_FIELD"
REFERENCE = "REFERENCE"
OUTPUT_DSM = "OUTPUT_DSM"
OUTPUT_IDS = "OUTPUT_IDS"
NODATA = -9999.0
# A solid's faces overlap in plan view, so as a 2D multipolygon it is always "invalid".
_SKIP_VALIDITY = getattr(getattr(Qgis, "ProcessingFeatureSourceFlag", None), "SkipGeometryValidityChecks",
                         None) or QgsProcessingFeatureSource.FlagSkipGeometryValidityChecks


def _xyz(coords) -> np.ndarray:
    ring = np.asarray(coords, np.float64)
    return ring if ring.shape[1] == 3 else np.column_stack([ring[:, :2], np.zeros(len(ring))])


def building_triangles(source, id_field: str, crs, context, feedback) -> dict:
    """{building id: triangles (T, 3, 3)} of a layer of 3D building solids, in `crs`."""
    from shapely import wkb

    transform = None
    if crs is not None and crs.isValid() and source.sourceCrs().isValid() and source.sourceCrs() != crs:
        transform = QgsCoordinateTransform(source.sourceCrs(), crs, context.transformContext())
    id_index = source.fields().indexOf(id_field) if id_field else -1
    models, flat_warned = {}, False
    for feature in source.getFeatures(QgsFeatureRequest(), _SKIP_VALIDITY):
        geometry = QgsGeometry(feature.geometry())
        if geometry.isEmpty():
            continue
        if transform is not None:
            geometry.transform(transform)
        faces = []
        for patch in solid_patches(geometry.constGet()):
            polygon = wkb.loads(bytes(QgsGeometry(patch.clone()).asWkb()))
            if not polygon.has_z and not flat_warned:
                feedback.reportError(common.tr("Some buildings have no Z: they render at height 0"))
                flat_warned = True
            faces.append([_xyz(polygon.exterior.coords)] + [_xyz(r.coords) for r in polygon.interiors])
        building = int(feature[id_index]) if id_index >= 0 and feature[id_index] is not None else int(feature.id())
        triangles = triangulate_faces(faces)
        models[building] = np.concatenate([models[building], triangles]) if building in models else triangles
    return models


def rasterize_layer(alg, parameters, context, feedback, source, grid: Raster, fill):
    """(DSM, mask, ids) of the BUILDINGS source on the grid of `grid`."""
    id_field = alg.parameterAsString(parameters, ID_FIELD, context)
    crs = common.qgis_crs(grid.crs_wkt)
    models = building_triangles(source, id_field, crs, context, feedback)
    if not models:
        feedback.reportError(alg.tr("The building layer holds no polygons: empty DSM and mask"))
    with common.core_errors():
        return rasterize_models(models, grid.transform, grid.shape, fill, common.core_progress(feedback))


class RasterizeModelsAlgorithm(common.RoofReconAlgorithm):
    NAME = "rasterizemodels"
    DISPLAY_NAME = "Rasterize building models"
    GROUP = "Evaluation"
    GROUP_ID = "evaluation"
    HELP = ("Renders 3D building solids (the BUILDINGS layer of 'Build building models', or any "
            "PolygonZ/MultiPolygonZ faces) to a DSM and a building mask on the grid of a reference raster, "
            "the way the paper renders its models for evaluation: each cell takes the highest roof "
            "above its centre. Cells without a model take the DTM when one is given, else nodata.")

    def initAlgorithm(self, config=None):
        self.addParameter(QgsProcessingParameterFeatureSource(
            common.BUILDINGS, self.tr("Building models (3D polygons)"), [SOURCE_VECTOR_POLYGON]))
        self.addParameter(QgsProcessingParameterField(
            ID_FIELD, self.tr("Building id field"), "building_id", common.BUILDINGS, optional=True))
        self.addParameter(QgsProcessingParameterRasterLayer(REFERENCE, self.tr("Grid of this raster")))
        self.addParameter(QgsProcessingParameterRasterLayer(
            common.DTM, self.tr("DTM for cells without a model"), optional=True))
        self.addParameter(QgsProcessingParameterRasterDestination(OUTPUT_DSM, self.tr("Model DSM")))
        self.addParameter(QgsProcessingParameterRasterDestination(common.OUTPUT_MASK, self.tr("Model building mask")))
        self.addParameter(QgsProcessingParameterRasterDestination(
            OUTPUT_IDS, self.tr("Model building ids"), optional=True, createByDefault=False))

    def process(self, parameters, context, feedback):
        source = self.parameterAsSource(parameters, common.BUILDINGS, context)
        if source is None:
            raise QgsProcessingException(self.invalidSourceError(parameters, common.BUILDINGS))
        grid = common.read_raster_parameter(self, parameters, context, REFERENCE)
        dtm = common.read_raster_parameter(self, parameters, context, common.DTM)
        fill = np.nan
        if dtm is not None:
            fill = resample_to_grid(dtm, grid)
        dsm, mask, ids = rasterize_layer(self, parameters, context, feedback, source, grid, fill)
        feedback.pushInfo(self.tr("{} buildings over {} cells").format(len(np.unique(ids[mask])), int(mask.sum())))
        outputs = {
            OUTPUT_DSM: common.write_raster_output(
                Raster(np.where(np.isfinite(dsm), dsm, NODATA).astype(np.float32), grid.transform,
                       grid.crs_wkt, NODATA),
                self.parameterAsOutputLayer(parameters, OUTPUT_DSM, context), self.outputs),
            common.OUTPUT_MASK: common.write_raster_output(
                Raster(mask.astype(np.uint8), grid.transform, grid.crs_wkt, None),
                self.parameterAsOutputLayer(parameters, common.OUTPUT_MASK, context), self.outputs),
        }
        ids_path = self.parameterAsOutputLayer(parameters, OUTPUT_IDS, context)
        if ids_path:
            outputs[OUTPUT_IDS] = common.write_raster_output(
                Raster(ids, grid.transform, grid.crs_wkt, NO_BUILDING), ids_path, self.outputs)
        return outputs


def resample_to_grid(raster: Raster, grid: Raster) -> np.ndarray:
    """`raster` on the cells of `grid` (nearest cell; NaN off it or on nodata), float64."""
    if raster.shape == grid.shape and raster.transform.almost_equals(grid.transform):
        return np.where(raster.valid(), raster.array.astype(np.float64), np.nan)
    x, y = grid.cell_centers()
    return raster.sample(np.column_stack([x.ravel(), y.ravel()])).reshape(grid.shape)


ALGORITHMS = [RasterizeModelsAlgorithm]
