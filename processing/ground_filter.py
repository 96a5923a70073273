"""Processing algorithm: Ground filter and DTM (cloth simulation, then a void-free terrain raster)."""
from __future__ import annotations

import numpy as np
from qgis.core import (
    QgsProcessingParameterBoolean,
    QgsProcessingParameterEnum,
    QgsProcessingParameterNumber,
    QgsProcessingParameterRasterDestination,
    QgsProcessingParameterRasterLayer,
)

from . import common
from ..core.pipeline import reclassified
from ..core.preparation.ground_filter import dtm_from_ground, ground_filter, ground_outside_buildings
from ..core.point_cloud import CLASS_GROUND

CLOTH_RESOLUTION = "CLOTH_RESOLUTION"
RIGIDNESS = "RIGIDNESS"
CLASS_THRESHOLD = "CLASS_THRESHOLD"
SLOPE_SMOOTHING = "SLOPE_SMOOTHING"
ITERATIONS = "ITERATIONS"
CELL_SIZE = "CELL_SIZE"


class GroundFilterAlgorithm(common.RoofReconAlgorithm):
    NAME = "groundfilter"
    REQUIRES = ("CSF", "threadpoolctl")
    DISPLAY_NAME = "Ground filter and DTM"
    GROUP = "Point cloud preparation"
    GROUP_ID = "preparation"
    HELP = ("Separates ground from everything above it with the Cloth Simulation Filter (Zhang et al. 2016): "
            "the cloud is turned upside down and a cloth of the given resolution and rigidness settles on it; "
            "points within the class threshold of the cloth are ground (class 2). Noisy satellite clouds are "
            "thinned to a low point per cell before the cloth is dropped. Writes the classified points and a "
            "DTM GeoTIFF (mean ground height per cell, voids under buildings filled by interpolation, same CRS "
            "as the points). Rigidness: 1 steep terrain, 2 relief, 3 flat city. With a building mask, ground points "
            "inside it (low roofs on a slope that the cloth took for ground) stay out of the DTM, which is "
            "interpolated under the buildings from the ground around them; so do the ground points within "
            "2 m of it, where stereo matching smears roof edges into the ground.")

    def initAlgorithm(self, config=None):
        common.add_points_parameter(self)
        self.addParameter(QgsProcessingParameterNumber(
            CLOTH_RESOLUTION, self.tr("Cloth resolution (m)"), QgsProcessingParameterNumber.Double, 2.0,
            minValue=0.1, maxValue=50.0))
        self.addParameter(QgsProcessingParameterEnum(
            RIGIDNESS, self.tr("Cloth rigidness"),
            [self.tr("1: steep slopes"), self.tr("2: relief"), self.tr("3: flat terrain")], defaultValue=1))
        self.addParameter(QgsProcessingParameterNumber(
            CLASS_THRESHOLD, self.tr("Class threshold: largest height of a ground point above the cloth (m)"),
            QgsProcessingParameterNumber.Double, 0.5, minValue=0.01, maxValue=10.0))
        self.addParameter(QgsProcessingParameterBoolean(
            SLOPE_SMOOTHING, self.tr("Slope smoothing (post-processing on steep slopes)"), False))
        self.addParameter(QgsProcessingParameterNumber(
            ITERATIONS, self.tr("Maximum cloth iterations"), QgsProcessingParameterNumber.Integer, 500,
            minValue=1, maxValue=10000))
        self.addParameter(QgsProcessingParameterNumber(
            CELL_SIZE, self.tr("DTM cell size (m)"), QgsProcessingParameterNumber.Double, 0.5,
            minValue=0.05, maxValue=100.0))
        common.add_points_destination(self, "Points with ground classified")
        self.addParameter(QgsProcessingParameterRasterLayer(
            common.MASK, self.tr("Building mask (optional: no ground inside it for the DTM)"), optional=True))
        self.addParameter(QgsProcessingParameterRasterDestination(common.OUTPUT_DTM, self.tr("DTM")))

    def process(self, parameters, context, feedback):
        cloud = common.read_points(self, parameters, context, feedback=feedback)
        mask = common.read_raster_parameter(self, parameters, context, common.MASK)
        if mask is not None:
            common.check_raster(self, cloud, mask, self.tr("building mask"), feedback)
        progress = common.core_progress(feedback)
        with common.core_errors():
            ground = ground_filter(
                cloud.xyz,
                cloth_resolution_m=self.parameterAsDouble(parameters, CLOTH_RESOLUTION, context),
                rigidness=self.parameterAsEnum(parameters, RIGIDNESS, context) + 1,
                class_threshold_m=self.parameterAsDouble(parameters, CLASS_THRESHOLD, context),
                slope_smoothing=self.parameterAsBool(parameters, SLOPE_SMOOTHING, context),
                iterations=self.parameterAsInt(parameters, ITERATIONS, context),
                progress=progress.part(0.0, 0.8))
            terrain = ground
            if mask is not None:
                ground = ground_outside_buildings(cloud.xyz, ground, mask, margin_m=0.0)  # roofs are no ground
                # ... and the roof edges smeared beside them stay out of the DTM, not out of the class
                terrain = ground_outside_buildings(cloud.xyz, ground, mask, progress)
            bounds = (*cloud.xyz[:, :2].min(axis=0), *cloud.xyz[:, :2].max(axis=0))
            dtm = dtm_from_ground(cloud.xyz[terrain], bounds,
                                  self.parameterAsDouble(parameters, CELL_SIZE, context), cloud.crs_wkt)
        progress.update(0.9)
        cloud.classification = reclassified(cloud.classification, ground, CLASS_GROUND)
        feedback.pushInfo(self.tr("{} of {} points are ground").format(int(np.count_nonzero(ground)), len(cloud)))
        dtm_path = common.write_raster_output(
            dtm, self.parameterAsOutputLayer(parameters, common.OUTPUT_DTM, context), self.outputs)
        points_path = common.write_points(
            cloud, self.parameterAsFileOutput(parameters, common.OUTPUT_POINTS, context), self.outputs)
        return {common.OUTPUT_POINTS: points_path, common.OUTPUT_DTM: dtm_path}


ALGORITHMS = [GroundFilterAlgorithm]
