"""Processing algorithm: Smooth and fill roofs (the paper's pre-processing of building points)."""
from __future__ import annotations

import numpy as np
from qgis.core import QgsProcessingException, QgsProcessingParameterBoolean, QgsProcessingParameterNumber

from . import common
from ..core.pipeline import with_filled_points
from ..core.point_cloud import CLASS_BUILDING, CLUSTER_ID
from ..core.preparation.smoothing import fill_holes, median_filter_heights, moving_least_squares

RADIUS = "RADIUS"
ORDER = "ORDER"
MEDIAN_RADIUS = "MEDIAN_RADIUS"
HEIGHT_BAND = "HEIGHT_BAND"
FILL = "FILL_HOLES"
MAX_TRIANGLE_AREA = "MAX_TRIANGLE_AREA"
GRID_STEP = "GRID_STEP"
MAX_EDGE = "MAX_EDGE"


class SmoothFillAlgorithm(common.RoofReconAlgorithm):
    NAME = "smoothroofs"
    DISPLAY_NAME = "Smooth and fill roofs"
    GROUP = "Point cloud preparation"
    GROUP_ID = "preparation"
    HELP = ("The paper's pre-processing of building points (those with cluster_id >= 0, or class 6 without "
            "clusters): moving least squares smoothing (a polynomial z = f(x, y) fitted to the neighbours "
            "within the radius), then median filtering of heights. Neighbourhoods stay inside a cluster and "
            "a height band, so walls, lower roofs and ground are not smeared into a roof. Hole filling "
            "triangulates each building's points and fills triangles larger than the threshold with points on "
            "a fixed grid (flagged synthetic in the LAS file); voids open to the outline or wider than the "
            "longest edge (courtyards, gaps between buildings) stay open. Other points pass unchanged.")

    def initAlgorithm(self, config=None):
        common.add_points_parameter(self, "Building points (cluster_id or class 6)")
        number = QgsProcessingParameterNumber
        self.addParameter(number(RADIUS, self.tr("MLS radius (m)"), number.Double, 1.5, minValue=0.1))
        self.addParameter(number(ORDER, self.tr("MLS polynomial order"), number.Integer, 2, minValue=0, maxValue=2))
        self.addParameter(number(MEDIAN_RADIUS, self.tr("Median filter radius (m, 0: off)"), number.Double, 1.0,
                                 minValue=0.0))
        self.addParameter(number(HEIGHT_BAND, self.tr("Height band of a neighbourhood (m)"), number.Double, 1.5,
                                 minValue=0.05))
        self.addParameter(QgsProcessingParameterBoolean(FILL, self.tr("Fill holes"), True))
        self.addParameter(number(MAX_TRIANGLE_AREA, self.tr("Fill triangles larger than (m²)"), number.Double, 2.0,
                                 minValue=0.01))
        self.addParameter(number(GRID_STEP, self.tr("Grid step of the filling points (m)"), number.Double, 0.5,
                                 minValue=0.05))
        self.addParameter(number(MAX_EDGE, self.tr("Longest triangle edge inside a building (m)"), number.Double,
                                 6.0, minValue=0.1))
        common.add_points_destination(self, "Smoothed and filled points")

    def process(self, parameters, context, feedback):
        cloud = common.read_points(self, parameters, context, require_crs=False, feedback=feedback)
        if CLUSTER_ID in cloud.extra:
            ids = cloud.extra[CLUSTER_ID].astype(np.int64)
        else:
            ids = np.where(cloud.classification == CLASS_BUILDING, 0, -1)
        roof = np.flatnonzero(ids >= 0)
        if len(roof) == 0 and CLUSTER_ID in cloud.extra:
            raise QgsProcessingException(self.tr(
                "No building points: all {} points have cluster_id -1 ('Extract building points' found no "
                "building in this cloud)").format(len(cloud)))
        if len(roof) == 0:
            raise QgsProcessingException(self.tr(
                "No building points: the {} points have no cluster_id dimension and none has class 6 "
                "(building); run 'Extract building points' first").format(len(cloud)))
        band = self.parameterAsDouble(parameters, HEIGHT_BAND, context)
        progress = common.core_progress(feedback)
        with common.core_errors():
            xyz = moving_least_squares(cloud.xyz[roof], self.parameterAsDouble(parameters, RADIUS, context),
                                       self.parameterAsInt(parameters, ORDER, context), progress.part(0.0, 0.6),
                                       cluster_id=ids[roof], height_band_m=band)
            median = self.parameterAsDouble(parameters, MEDIAN_RADIUS, context)
            if median > 0:
                xyz = median_filter_heights(xyz, median, cluster_id=ids[roof], height_band_m=band,
                                            progress=progress.part(0.6, 0.8))
            new_xyz, new_ids = np.zeros((0, 3)), np.zeros(0, np.int32)
            if self.parameterAsBool(parameters, FILL, context):
                new_xyz, new_ids = fill_holes(
                    xyz, self.parameterAsDouble(parameters, MAX_TRIANGLE_AREA, context),
                    self.parameterAsDouble(parameters, GRID_STEP, context), cluster_id=ids[roof],
                    max_edge_m=self.parameterAsDouble(parameters, MAX_EDGE, context), return_cluster_id=True,
                    progress=progress.part(0.8, 0.95))
        smoothed = cloud.xyz.copy()
        smoothed[roof] = xyz
        cloud.xyz = smoothed
        cloud = with_filled_points(cloud, roof, new_xyz, new_ids)
        feedback.pushInfo(self.tr("{} roof points smoothed, {} points added in holes").format(len(roof),
                                                                                             len(new_xyz)))
        out = common.write_points(cloud, self.parameterAsFileOutput(parameters, common.OUTPUT_POINTS, context),
                                  self.outputs)
        return {common.OUTPUT_POINTS: out}


ALGORITHMS = [SmoothFillAlgorithm]
