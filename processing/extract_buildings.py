"""Processing algorithm: Extract building points (mask + height above DTM, Euclidean clusters)."""
from __future__ import annotations

import numpy as np
from qgis.core import (
    QgsGeometry,
    QgsProcessingException,
    QgsProcessingParameterBoolean,
    QgsProcessingParameterFeatureSink,
    QgsProcessingParameterNumber,
    QgsProcessingParameterRasterDestination,
    QgsProcessingParameterRasterLayer,
)

from . import common
from ..core.pipeline import reclassified
from ..core.preparation.extraction import extract_building_points
from ..core.preparation.building_points import cluster_footprints
from ..core.point_cloud import CLASS_BUILDING, CLUSTER_ID
from ..qgis_compat import WKB_POLYGON

MIN_HEIGHT = "MIN_HEIGHT"
TOLERANCE = "TOLERANCE"
MIN_POINTS = "MIN_POINTS"
MAX_POINTS = "MAX_POINTS"
SEED_HEIGHT = "SEED_HEIGHT"
MASK_CELL = "MASK_CELL"
GROW = "GROW"
ALIGN = "ALIGN"
ADD_MISSED = "ADD_MISSED"
DROP_CROWNS = "DROP_CROWNS"
FOOTPRINT_FIELDS = [("cluster_id", int), ("n_points", int), ("min_height", float), ("median_height", float),
                    ("max_height", float)]


class ExtractBuildingsAlgorithm(common.RoofReconAlgorithm):
    NAME = "extractbuildings"
    DISPLAY_NAME = "Extract building points"
    GROUP = "Point cloud preparation"
    GROUP_ID = "preparation"
    HELP = ("Building points are the points inside the building mask (any cell value > 0) and at least the "
            "minimum height above the DTM; they get class 6 and are split into buildings by Euclidean cluster "
            "extraction (points closer than the tolerance are linked; clusters outside the size limits get "
            "cluster_id -1); smooth, non-green points above the minimum height just outside the mask (a shifted "
            "or eroded mask cuts roof edges off) join the nearest building up to the growth distance, unless they lie "
            "more than 2 m below the roof beside them (walls, ground smeared up). A given mask is first moved onto "
            "the points (the translation, up to the alignment distance, that puts the most high and the fewest low "
            "points inside it: map footprints are offset from satellite clouds by their geolocation error), and "
            "buildings it misses are added: regions of a mask derived from the points (see below) at least 2 m "
            "from every mapped building, at least 20 m2 and smooth as a whole; tree crowns the mask covers are "
            "dropped: patches of green points at least 4 m2 and rough as a whole, on buildings not green as a whole. "
            "Without a mask, one is derived as Danesfield's height segmentation did: cells "
            "above the minimum height whose points are smooth (trees are rough and green), grown from seeds "
            "above the seed height, small and thin regions dropped; it can be saved as a GeoTIFF. Optional "
            "output: a concave-hull footprint per cluster with its point count and heights above the DTM.")

    def initAlgorithm(self, config=None):
        common.add_points_parameter(self)
        self.addParameter(QgsProcessingParameterRasterLayer(common.DTM, self.tr("DTM")))
        self.addParameter(QgsProcessingParameterRasterLayer(
            common.MASK, self.tr("Building mask (empty: derive one from the points)"), optional=True))
        number = QgsProcessingParameterNumber
        self.addParameter(number(MIN_HEIGHT, self.tr("Minimum height above the DTM (m)"), number.Double, 2.0,
                                 minValue=0.0))
        self.addParameter(number(TOLERANCE, self.tr("Cluster tolerance (m)"), number.Double, 2.0, minValue=0.01))
        self.addParameter(number(MIN_POINTS, self.tr("Minimum points per cluster"), number.Integer, 100, minValue=1))
        self.addParameter(number(MAX_POINTS, self.tr("Maximum points per cluster"), number.Integer, 600000,
                                 minValue=1))
        self.addParameter(number(SEED_HEIGHT, self.tr("Seed height of a derived mask (m)"), number.Double, 4.0,
                                 minValue=0.0))
        self.addParameter(number(MASK_CELL, self.tr("Cell size of a derived mask (m)"), number.Double, 0.5,
                                 minValue=0.05))
        self.addParameter(number(GROW, self.tr("Grow clusters beyond the mask edge by up to (m; 0: off)"),
                                 number.Double, 2.0, minValue=0.0))
        self.addParameter(number(ALIGN, self.tr("Align the mask to the points by up to (m; 0: off)"),
                                 number.Double, 3.0, minValue=0.0))
        self.addParameter(QgsProcessingParameterBoolean(
            ADD_MISSED, self.tr("Add buildings the mask misses, found from the points"), True))
        self.addParameter(QgsProcessingParameterBoolean(
            DROP_CROWNS, self.tr("Drop tree crowns the mask covers (compact rough green patches)"), True))
        common.add_points_destination(self, "Points with building class and cluster_id")
        self.addParameter(QgsProcessingParameterFeatureSink(
            common.FOOTPRINTS, self.tr("Cluster footprints"), optional=True, createByDefault=False))
        self.addParameter(QgsProcessingParameterRasterDestination(
            common.OUTPUT_MASK, self.tr("Derived building mask"), optional=True, createByDefault=False))

    def process(self, parameters, context, feedback):
        cloud = common.read_points(self, parameters, context, require_crs=False, feedback=feedback)
        dtm = common.read_raster_parameter(self, parameters, context, common.DTM)
        if dtm is None:
            raise QgsProcessingException(self.tr("A DTM is required: run 'Ground filter and DTM' first"))
        common.check_raster(self, cloud, dtm, "DTM", feedback)
        mask = common.read_raster_parameter(self, parameters, context, common.MASK)
        if mask is not None:
            common.check_raster(self, cloud, mask, "building mask", feedback)
            common.check_mask_selects(self, cloud, mask)
        progress = common.core_progress(feedback)
        results = {}
        with common.core_errors():
            found = extract_building_points(
                cloud, dtm, mask, self.parameterAsDouble(parameters, MIN_HEIGHT, context),
                self.parameterAsDouble(parameters, TOLERANCE, context),
                self.parameterAsInt(parameters, MIN_POINTS, context),
                self.parameterAsInt(parameters, MAX_POINTS, context),
                self.parameterAsDouble(parameters, SEED_HEIGHT, context),
                self.parameterAsDouble(parameters, MASK_CELL, context),
                grow_m=self.parameterAsDouble(parameters, GROW, context),
                align_m=self.parameterAsDouble(parameters, ALIGN, context),
                add_missed=self.parameterAsBool(parameters, ADD_MISSED, context),
                drop_crowns=self.parameterAsBool(parameters, DROP_CROWNS, context), progress=progress)
        if found.derived_mask is not None and parameters.get(common.OUTPUT_MASK):
            results[common.OUTPUT_MASK] = common.write_raster_output(
                found.derived_mask, self.parameterAsOutputLayer(parameters, common.OUTPUT_MASK, context),
                self.outputs)
        if mask is not None:
            feedback.pushInfo(self.tr("Building mask moved by {:.2f}, {:.2f} m onto the points").format(
                *found.mask_shift_m))
            feedback.pushInfo(self.tr("{} points of buildings the mask misses added").format(found.added_points))
            feedback.pushInfo(self.tr("{} points of tree crowns on mapped buildings dropped").format(
                found.crown_points))
        feedback.pushInfo(self.tr("{} points beyond the mask edge joined their building").format(found.grown_points))
        selected, ids = found.selected, found.cluster_id
        index = np.flatnonzero(selected)
        if len(index) == 0:
            feedback.pushWarning(no_building_message(self, cloud, dtm, mask, parameters, context))
        cloud.classification = reclassified(cloud.classification, selected, CLASS_BUILDING)
        cloud = cloud.with_dimension(CLUSTER_ID, ids)
        n_clusters = int(ids.max()) + 1
        feedback.pushInfo(self.tr("{} building points, {} clusters").format(len(index), n_clusters))
        if parameters.get(common.FOOTPRINTS):
            results[common.FOOTPRINTS] = self.footprints(parameters, context, cloud, ids, dtm)
        progress.update(0.95)
        results[common.OUTPUT_POINTS] = common.write_points(
            cloud, self.parameterAsFileOutput(parameters, common.OUTPUT_POINTS, context), self.outputs)
        return results

    def footprints(self, parameters, context, cloud, ids, dtm):
        rows = []
        for fp in cluster_footprints(cloud.xyz, ids, dtm):
            attributes = [fp["cluster_id"], fp["n_points"], fp["min_height_m"], fp["median_height_m"],
                          fp["max_height_m"]]
            for part in getattr(fp["polygon"], "geoms", [fp["polygon"]]):  # Polygon layer: one row per part
                rows.append((QgsGeometry.fromWkt(part.wkt), attributes))
        return common.write_features(self, parameters, context, common.FOOTPRINTS,
                                     common.make_fields(FOOTPRINT_FIELDS), WKB_POLYGON,
                                     common.qgis_crs(cloud.crs_wkt), rows)


def no_building_message(alg, cloud, dtm, mask, parameters, context) -> str:
    """Why no building point was found, with the numbers: nothing above the DTM, or nothing in the mask."""
    min_height = alg.parameterAsDouble(parameters, MIN_HEIGHT, context)
    above = cloud.xyz[:, 2] - dtm.sample(cloud.xyz[:, :2])
    high = int(np.count_nonzero(above >= min_height))
    highest = np.nanmax(above) if np.isfinite(above).any() else float("nan")
    text = alg.tr("No building found above the DTM: {} of {} points are at least {:.1f} m above it "
                  "(the highest {:.1f} m)").format(high, len(cloud), min_height, highest)
    if mask is not None:
        text += alg.tr("; the mask selects {} of them").format(
            int(np.count_nonzero(mask.set_at(cloud.xyz[:, :2])[0] & (above >= min_height))))
    return text + alg.tr("; the output has no cluster")


ALGORITHMS = [ExtractBuildingsAlgorithm]
