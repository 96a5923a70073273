"""Processing algorithm: Fit roof primitives (multi-cue hierarchical RANSAC and the baselines)."""
from __future__ import annotations

import numpy as np
from qgis.core import (
    QgsGeometry,
    QgsProcessingException,
    QgsProcessingParameterBoolean,
    QgsProcessingParameterEnum,
    QgsProcessingParameterFeatureSink,
    QgsProcessingParameterNumber,
)
from scipy.spatial import ConvexHull
from shapely.geometry import LineString, Polygon

try:
    from scipy.spatial import QhullError
except ImportError:  # scipy < 1.8 names it only here
    from scipy.spatial.qhull import QhullError

from . import common
from .layers import load_labelled_points
from ..core.point_cloud import CLUSTER_ID, PRIMITIVE_ID, ROOF_SHAPE, ROOF_SHAPES
from ..core.primitives.records import primitive_record
from ..core.primitives.parameters import RansacParameters
from ..core.primitives.fitting import METHODS
from ..core.pipeline import PipelineConfig, PipelineState, roof_primitives
from ..qgis_compat import WKB_POLYGON

METHOD = "METHOD"
ADAPT_TO_NOISE = "ADAPT_TO_NOISE"
# (parameter name, RansacParameters field, label, type, minimum, maximum)
NUMBERS = [
    ("DISTANCE_THRESHOLD", "distance_threshold_m", "Inlier distance threshold (m)", float, 0.01, 10.0),
    ("SIGMA_DIS", "sigma_dis_m", "Distance weight sigma (m)", float, 0.01, 10.0),
    ("SIGMA_NV", "sigma_nv", "Normal weight sigma", float, 0.01, 10.0),
    ("SIGMA_RGB", "sigma_rgb", "Colour weight sigma (colours 0-1)", float, 0.01, 10.0),
    ("MAX_PLANE_MSE", "max_plane_mse_m2", "Maximum plane MSE (m²)", float, 0.0001, 100.0),
    ("ITERATIONS", "iterations", "Hypotheses per primitive (at most)", int, 16, 100000),
    ("MIN_POINTS", "min_points", "Minimum points per roof primitive", int, 3, 1000000),
    ("LEVELS", "levels", "Pyramid levels", int, 1, 6),
    ("CELL_SIZE", "cell_size_m", "Pyramid cell on level 0 (m)", float, 0.05, 10.0),
    ("MIN_RADIUS", "min_radius_m", "Minimum cylinder/sphere radius (m)", float, 0.1, 1000.0),
    ("MAX_RADIUS", "max_radius_m", "Maximum cylinder/sphere radius (m)", float, 0.1, 10000.0),
    ("MAX_SECONDS", "max_seconds_per_building", "Time limit per building (s)", float, 0.1, 3600.0),
]
METHOD_LABELS = ["Multi-cue hierarchical RANSAC (the paper)", "Multi-cue RANSAC, level 0 only",
                 "Plain iterative RANSAC", "Region growing on normals, loose thresholds",
                 "Region growing on normals, strict thresholds"]
PARAM_FIELDS = ["normal_x", "normal_y", "normal_z", "d", "axis_point_x", "axis_point_y", "axis_point_z",
                "axis_dir_x", "axis_dir_y", "axis_dir_z", "radius", "t_min", "t_max",
                "center_x", "center_y", "center_z"]
FIELDS = ([("primitive_id", int), ("building_id", int), ("shape", str), ("roof_shape", int), ("kind", str)]
          + [(name, float) for name in PARAM_FIELDS]
          + [("slope_deg", float), ("azimuth_deg", float), ("rmse_m", float), ("n_inliers", int),
             ("level", int), ("params", str), ("evidence", str)])


class FitPrimitivesAlgorithm(common.RoofReconAlgorithm):
    NAME = "fitprimitives"
    DISPLAY_NAME = "Fit roof primitives"
    GROUP = "Roof primitives"
    GROUP_ID = "primitives"
    HELP = ("Fits roof primitives per building to points labelled with cluster_id and roof_shape (the "
            "paper's section 4): flat and sloped points get planes by multi-cue hierarchical RANSAC (score "
            "weighted by point-plane distance, normal and colour agreement, fitted coarse to fine on a "
            "median-height point pyramid, each plane checked for connectedness); cylindrical and spherical "
            "points get cylinders and spheres by RANSAC, and what those reject is fitted with planes. "
            "Curved against planar is decided on evidence, with the network as the prior: a sphere whose "
            "points do not cover a disc in plan (a rounded hip or gable) and a cylinder the network doubts "
            "(mean roof_shape_prob under 0.6) whose points planes mostly hold become those planes, and their "
            "points' roof_shape becomes sloped or flat; the evidence is in each primitive's 'evidence' field. "
            "Outputs the points with primitive_id and one row per primitive (parameters, slope, azimuth, "
            "RMSE, inlier count, pyramid level; geometry: convex hull of its points). METHOD also offers "
            "the baselines the paper compares with. The defaults suit satellite clouds after 'Smooth and "
            "fill roofs'; for unsmoothed clouds use a threshold of about 0.8 m (distance sigma 0.5 m, MSE "
            "0.25 m²). With 'Adapt thresholds to the measured roof noise' (on by default) the roofs' noise is "
            "measured (spread about the dominant plane of 12 m roof patches): below 0.06 m the threshold, "
            "distance sigma and MSE are scaled down with it, to 0.3 times at most (airborne lidar gets "
            "about 0.15 m, so dormers and chimneys become primitives of their own); above 0.12 m (roofs bent "
            "by a wide matching window and correlated noise) they are scaled up, to 2 times at most. Same "
            "seed, same result.")

    def initAlgorithm(self, config=None):
        common.add_points_parameter(self, "Labelled building points with cluster_id and roof_shape (LAS/LAZ)")
        self.addParameter(QgsProcessingParameterEnum(METHOD, self.tr("Method"),
                                                     [self.tr(m) for m in METHOD_LABELS], defaultValue=0))
        defaults = RansacParameters()
        for name, attr, label, kind, lo, hi in NUMBERS:
            number = QgsProcessingParameterNumber.Double if kind is float else QgsProcessingParameterNumber.Integer
            self.addParameter(QgsProcessingParameterNumber(name, self.tr(label), number,
                                                           getattr(defaults, attr), minValue=lo, maxValue=hi))
        self.addParameter(QgsProcessingParameterBoolean(
            ADAPT_TO_NOISE, self.tr("Adapt thresholds to the measured roof noise"), True))
        common.add_seed_parameter(self)
        common.add_points_destination(self, "Points with primitive_id")
        self.addParameter(QgsProcessingParameterFeatureSink(common.PRIMITIVES, self.tr("Roof primitives")))

    def process(self, parameters, context, feedback):
        cloud = common.read_points(self, parameters, context, require_crs=False, feedback=feedback)
        for name, stage in ((CLUSTER_ID, "Extract building points"), (ROOF_SHAPE, "Segment roof shapes")):
            if name not in cloud.extra:
                raise QgsProcessingException(self.tr("The points have no {} dimension: run '{}' first")
                                             .format(name, stage))
        params = RansacParameters()
        for name, attr, _, kind, _, _ in NUMBERS:
            value = (self.parameterAsDouble if kind is float else self.parameterAsInt)(parameters, name, context)
            setattr(params, attr, kind(value))
        if params.min_radius_m > params.max_radius_m:
            raise QgsProcessingException(self.tr("The minimum radius is larger than the maximum radius"))
        config = PipelineConfig(seed=self.parameterAsInt(parameters, common.SEED, context),
                                adapt_to_noise=self.parameterAsBoolean(parameters, ADAPT_TO_NOISE, context),
                                ransac_parameters=params, ransac_method=METHODS[self.parameterAsEnum(parameters, METHOD, context)])
        state = PipelineState(cloud=cloud)
        with common.core_errors():
            roof_primitives(state, config, common.core_progress(feedback).part(0.0, 0.9))   # the pipeline's stage 5
        primitive_id, primitives = state.cloud.extra[PRIMITIVE_ID], state.primitives
        labelled = state.network_roof_shape < 4
        feedback.pushInfo(self.tr("{:.1f} % of the labelled points fitted").format(
            100.0 * np.mean(primitive_id[labelled] >= 0) if np.any(labelled) else 0.0))
        out = common.write_points(state.cloud, self.parameterAsFileOutput(parameters, common.OUTPUT_POINTS, context),
                                  self.outputs)
        order = np.argsort(primitive_id, kind="stable")
        starts = np.searchsorted(primitive_id[order], np.arange(len(primitives) + 1))
        rows = []
        for p in primitives:
            members = order[starts[p.primitive_id]:starts[p.primitive_id + 1]]
            rec = primitive_record(p)
            rec["shape"] = ROOF_SHAPES[p.roof_shape]
            rows.append((hull_geometry(cloud.xyz[members, :2]), [rec.get(name) for name, _ in FIELDS]))
        dest = common.write_features(self, parameters, context, common.PRIMITIVES, common.make_fields(FIELDS),
                                     WKB_POLYGON, common.qgis_crs(cloud.crs_wkt), rows)
        load_labelled_points(context, feedback, out)
        return {common.OUTPUT_POINTS: out, common.PRIMITIVES: dest}


def hull_geometry(xy: np.ndarray):
    """Convex hull of a primitive's points in plan (a thin polygon when they are collinear)."""
    try:
        hull = Polygon(xy[ConvexHull(xy).vertices])
    except (QhullError, ValueError):
        lo, hi = xy.min(axis=0), xy.max(axis=0)
        hull = LineString([tuple(lo), tuple(hi)]).buffer(0.05)
    return QgsGeometry.fromWkt(hull.wkt)


ALGORITHMS = [FitPrimitivesAlgorithm]
