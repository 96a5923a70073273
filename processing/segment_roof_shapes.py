"""Processing algorithm: Segment roof shapes (the paper's per-point roof shape classifier)."""
from __future__ import annotations

import numpy as np
from qgis.core import (
    QgsProcessingException,
    QgsProcessingParameterFeatureSink,
    QgsProcessingParameterFeatureSource,
    QgsProcessingParameterField,
    QgsProcessingParameterFile,
)

from . import common
from .layers import load_labelled_points
from ..core.point_cloud import CLUSTER_ID, ROOF_SHAPE, ROOF_SHAPE_PROB, ROOF_SHAPES, SHAPE_NONE
from ..qgis_compat import FILE_BEHAVIOR_FILE, SOURCE_VECTOR_POLYGON

MODEL = "MODEL"
FOOTPRINT_ID = "FOOTPRINT_ID"
OUTPUT_FOOTPRINTS = "OUTPUT_FOOTPRINTS"


def import_roof_shape():
    """The core module, or a message naming how to install PyTorch."""
    try:
        import torch  # noqa: F401
    except ImportError as exc:
        raise QgsProcessingException(common.tr(
            "Roof shape segmentation needs PyTorch, which is not installed in QGIS's Python: "
            "run `pip install torch` in it (or install the OS package, e.g. python3-torch)")) from exc
    from ..core import roof_shape
    return roof_shape


def model_problem(path) -> "str | None":
    """Why a MODEL file cannot be used, or None: checked before any work (process reads it again, cheaply)."""
    if not path:
        return None
    try:
        with common.core_errors():
            import_roof_shape().load_roof_shape_model(path)
    except QgsProcessingException as exc:
        return f"{MODEL}: {exc}"
    return None


def majority_shapes(cluster_id: np.ndarray, shape: np.ndarray) -> dict:
    """cluster id -> (majority shape code, its share of the cluster's labelled points)."""
    ok = (cluster_id >= 0) & (shape != SHAPE_NONE)
    if not ok.any():
        return {}
    ids, inverse = np.unique(cluster_id[ok], return_inverse=True)
    counts = np.zeros((len(ids), len(ROOF_SHAPES)), np.int64)
    np.add.at(counts, (inverse, shape[ok].astype(np.int64)), 1)
    best = counts.argmax(axis=1)
    share = counts.max(axis=1) / counts.sum(axis=1)
    return {int(c): (int(b), float(s)) for c, b, s in zip(ids, best, share)}


class SegmentRoofShapesAlgorithm(common.RoofReconAlgorithm):
    NAME = "segmentroofshapes"
    REQUIRES = ("torch",)
    DISPLAY_NAME = "Segment roof shapes"
    GROUP = "Roof shape"
    GROUP_ID = "roofshape"
    HELP = ("Labels every point of every building cluster (cluster_id >= 0) with its roof shape: 0 flat, "
            "1 sloped, 2 cylindrical, 3 spherical (extra dimensions roof_shape and roof_shape_prob; 255 for "
            "points outside clusters and for clusters too small or degenerate to carry a roof). A PointNet-"
            "style network trained on synthesized roofs (the paper's section 3) runs on overlapping tiles of "
            "each cluster and averages their votes, so large buildings are covered whole. VIEWS (advanced): "
            "the votes of more views of each cluster, turned about z, thinned and tiled anew, are averaged "
            "too (4 views: about 1.5 points more accurate on synthetic scenes, about 3 times slower). "
            "MODEL: weights made by 'Train roof shape model' (default: the shipped model). FOOTPRINTS: "
            "optional cluster footprints; the output footprints get each building's majority shape.")

    def initAlgorithm(self, config=None):
        common.add_points_parameter(self, "Building points with cluster_id (LAS/LAZ)")
        self.addParameter(QgsProcessingParameterFile(
            MODEL, self.tr("Roof shape model (.pt; empty: the shipped model)"), behavior=FILE_BEHAVIOR_FILE,
            fileFilter="PyTorch weights (*.pt)", optional=True))
        self.addParameter(QgsProcessingParameterFeatureSource(
            common.FOOTPRINTS, self.tr("Cluster footprints"), [SOURCE_VECTOR_POLYGON], optional=True))
        self.addParameter(QgsProcessingParameterField(
            FOOTPRINT_ID, self.tr("Cluster id field of the footprints"), "cluster_id", common.FOOTPRINTS,
            optional=True))
        common.add_seed_parameter(self)
        common.add_views_parameter(self)
        common.add_points_destination(self, "Points with roof shapes")
        self.addParameter(QgsProcessingParameterFeatureSink(
            OUTPUT_FOOTPRINTS, self.tr("Footprints with roof shapes"), optional=True,
            createByDefault=False))

    def check_inputs(self, parameters, context):
        return model_problem(self.parameterAsFile(parameters, MODEL, context))

    def process(self, parameters, context, feedback):
        roof_shape = import_roof_shape()
        cloud = common.read_points(self, parameters, context, require_crs=False, feedback=feedback)
        if CLUSTER_ID not in cloud.extra:
            raise QgsProcessingException(self.tr(
                "The points have no cluster_id dimension: run 'Extract building points' first"))
        if not np.any(cloud.extra[CLUSTER_ID] >= 0):
            feedback.pushWarning(self.tr("No building points: all {} points have cluster_id -1; every point "
                                         "gets roof_shape 255").format(len(cloud)))
        model_path = self.parameterAsFile(parameters, MODEL, context) or None
        with common.core_errors():
            model = roof_shape.load_roof_shape_model(model_path)
            shape, prob = roof_shape.segment_roof_shapes(
                cloud.xyz, cloud.extra[CLUSTER_ID], cloud.rgb, model=model,
                seed=self.parameterAsInt(parameters, common.SEED, context), threads=common.cpu_threads(),
                views=self.parameterAsInt(parameters, common.VIEWS, context),
                progress=common.core_progress(feedback).part(0.0, 0.9))
        cloud = cloud.with_dimension(ROOF_SHAPE, shape).with_dimension(ROOF_SHAPE_PROB, prob)
        labelled = shape != SHAPE_NONE
        counts = np.bincount(shape[labelled], minlength=len(ROOF_SHAPES))
        feedback.pushInfo(self.tr("Labelled points: ") + ", ".join(
            f"{name} {int(n)}" for name, n in zip(ROOF_SHAPES, counts)))
        out = common.write_points(cloud, self.parameterAsFileOutput(parameters, common.OUTPUT_POINTS, context),
                                  self.outputs)
        results = {common.OUTPUT_POINTS: out}
        load_labelled_points(context, feedback, out)
        source = self.parameterAsSource(parameters, common.FOOTPRINTS, context)
        if source is not None and parameters.get(OUTPUT_FOOTPRINTS) is not None:
            results[OUTPUT_FOOTPRINTS] = self.footprints(parameters, context, source, cloud.extra[CLUSTER_ID], shape)
        return results

    def footprints(self, parameters, context, source, cluster_id, shape):
        """The input footprints with roof_shape (majority name), roof_shape_code and roof_shape_share."""
        field = self.parameterAsString(parameters, FOOTPRINT_ID, context) or "cluster_id"
        index = source.fields().lookupField(field)
        if index < 0:
            raise QgsProcessingException(self.tr("The footprints have no field '{}'").format(field))
        majority = majority_shapes(cluster_id, shape)
        fields = source.fields()
        for f in common.make_fields([("roof_shape", str), ("roof_shape_code", int), ("roof_shape_share", float)]):
            fields.append(f)
        rows = []
        for feature in source.getFeatures():
            value = feature.attributes()[index]
            code, share = majority.get(int(value), (None, None)) if value is not None else (None, None)
            rows.append((feature.geometry(), feature.attributes()
                         + [ROOF_SHAPES[code] if code is not None else None, code, share]))
        return common.write_features(self, parameters, context, OUTPUT_FOOTPRINTS, fields, source.wkbType(),
                                     source.sourceCrs(), rows)


ALGORITHMS = [SegmentRoofShapesAlgorithm]
