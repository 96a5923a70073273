"""Processing algorithm: Evaluate reconstruction (the paper's 2D/3D completeness, correctness, IoU)."""
from __future__ import annotations

import json

import numpy as np
from qgis.core import (
    QgsProcessingException,
    QgsProcessingOutputNumber,
    QgsProcessingParameterBoolean,
    QgsProcessingParameterFeatureSink,
    QgsProcessingParameterFeatureSource,
    QgsProcessingParameterField,
    QgsProcessingParameterFileDestination,
    QgsProcessingParameterNumber,
    QgsProcessingParameterRasterLayer,
    QgsProcessingParameterString,
)

from . import common
from .rasterize_models import ID_FIELD, rasterize_layer, resample_to_grid
from ..core.evaluation.metrics import evaluate_reconstruction
from ..core.evaluation.report import write_evaluation_report
from ..core.io.files import atomic_output
from ..core.raster import Raster
from ..qgis_compat import SOURCE_VECTOR, SOURCE_VECTOR_POLYGON, WKB_NOGEOMETRY

REFERENCE_DSM, REFERENCE_DTM, REFERENCE_MASK = "REFERENCE_DSM", "REFERENCE_DTM", "REFERENCE_MASK"
TEST_DSM, TEST_MASK = "TEST_DSM", "TEST_MASK"
TRUTH_FIELD, ALIGN, MAX_SHIFT = "TRUTH_FIELD", "ALIGN", "MAX_SHIFT"
OUTPUT_TABLE, OUTPUT_JSON, OUTPUT_HTML = "OUTPUT_TABLE", "OUTPUT_JSON", "OUTPUT_HTML"
SCORES = ("comp_2d", "corr_2d", "iou_2d", "comp_3d", "corr_3d", "iou_3d", "height_error_68_m")
TEST_HEIGHT_M = 2.0   # a test DSM without a mask: buildings are cells this far above the DTM
TABLE_FIELDS = [("scope", str), ("ref_building", int), ("test_building", int), ("matched", int),
                ("area_ref_m2", float), ("area_test_m2", float), ("fn_area_m2", float),
                ("fp_area_m2", float)] + [(k, float) for k in SCORES]


class EvaluateReconstructionAlgorithm(common.RoofReconAlgorithm):
    NAME = "evaluate"
    DISPLAY_NAME = "Evaluate reconstruction"
    GROUP = "Evaluation"
    GROUP_ID = "evaluation"
    HELP = ("Scores a reconstruction against a reference DSM, DTM and building mask (e.g. from airborne "
            "lidar, as CORE3D supplies it), as in the paper's section 5 and Bosch et al. 2017: 2D and 3D "
            "completeness, correctness and IoU, the height error (68th percentile of |dDSM|), per-building "
            "matching at IoU 0.5, and per-point roof-shape accuracy when a point cloud with truth and "
            "predicted roof_shape is given. The test is the BUILDINGS layer (rendered on the reference "
            "grid) or a test DSM with its mask. ALIGN first searches the XY shift (up to the maximum "
            "shift) and the median Z offset that fit the reference best. Writes a table, a JSON file and "
            "an HTML report with error maps.")

    def initAlgorithm(self, config=None):
        for name, label in ((REFERENCE_DSM, "Reference DSM"), (REFERENCE_DTM, "Reference DTM"),
                            (REFERENCE_MASK, "Reference building mask")):
            self.addParameter(QgsProcessingParameterRasterLayer(name, self.tr(label)))
        self.addParameter(QgsProcessingParameterFeatureSource(
            common.BUILDINGS, self.tr("Building models to evaluate"), [SOURCE_VECTOR_POLYGON], optional=True))
        self.addParameter(QgsProcessingParameterField(
            ID_FIELD, self.tr("Building id field"), "building_id", common.BUILDINGS, optional=True))
        self.addParameter(QgsProcessingParameterRasterLayer(
            TEST_DSM, self.tr("Test DSM (instead of building models)"), optional=True))
        self.addParameter(QgsProcessingParameterRasterLayer(
            TEST_MASK, self.tr("Test building mask (with the test DSM)"), optional=True))
        common.add_points_parameter(self, "Points with true and predicted roof_shape", optional=True,
                                    with_crs=False)
        self.addParameter(QgsProcessingParameterString(
            TRUTH_FIELD, self.tr("Dimension with the true roof shape"), "truth_roof_shape", optional=True))
        self.addParameter(QgsProcessingParameterBoolean(ALIGN, self.tr("Align XY and Z first"), False))
        self.addParameter(QgsProcessingParameterNumber(
            MAX_SHIFT, self.tr("Maximum alignment shift (m)"), QgsProcessingParameterNumber.Double, 10.0,
            minValue=0.0, maxValue=100.0))
        self.addParameter(QgsProcessingParameterFeatureSink(
            OUTPUT_TABLE, self.tr("Evaluation table"), SOURCE_VECTOR))
        self.addParameter(QgsProcessingParameterFileDestination(
            OUTPUT_JSON, self.tr("Scores (JSON)"), "JSON files (*.json)", optional=True))
        self.addParameter(QgsProcessingParameterFileDestination(
            OUTPUT_HTML, self.tr("Evaluation report"), "HTML files (*.html)"))
        for key in SCORES + ("n_ref_buildings", "n_matched"):
            self.addOutput(QgsProcessingOutputNumber(key.upper(), key))

    def processAlgorithm(self, parameters, context, feedback):
        ref_dsm = common.read_raster_parameter(self, parameters, context, REFERENCE_DSM)
        ref_dtm = resample_to_grid(common.read_raster_parameter(self, parameters, context, REFERENCE_DTM), ref_dsm)
        mask_values = mask_on_grid(common.read_raster_parameter(self, parameters, context, REFERENCE_MASK), ref_dsm)
        ref_mask = np.nan_to_num(mask_values, nan=0.0) != 0
        ref_valid = ref_dsm.valid() & np.isfinite(ref_dtm) & np.isfinite(mask_values)
        test_dsm, test_mask, test_ids = self.test_rasters(parameters, context, feedback, ref_dsm, ref_dtm)
        truth, predicted = self.shapes(parameters, context, feedback)
        with common.core_errors():
            scores = evaluate_reconstruction(
                np.where(ref_valid, ref_dsm.array, np.nan), ref_dtm, ref_mask, test_dsm, test_mask,
                ref_dsm.cell_size, ref_valid=ref_valid, test_ids=test_ids, truth_shapes=truth,
                predicted_shapes=predicted, align=self.parameterAsBool(parameters, ALIGN, context),
                max_shift_m=self.parameterAsDouble(parameters, MAX_SHIFT, context))
            feedback.setProgress(80)
            html = write_evaluation_report(self.parameterAsFileOutput(parameters, OUTPUT_HTML, context),
                                           scores, ref_dsm.array, test_dsm, ref_mask, test_mask, ref_valid)
        summary = scores.as_dict()
        feedback.pushInfo(", ".join(f"{k} {summary[k]:.3f}" for k in SCORES if summary[k] is not None))
        c = summary["counts"]
        rows = [(None, ["all", 0, 0, scores.n_matched, None, None, c["fn_2d_m2"], c["fp_2d_m2"]]
                 + [summary[k] for k in SCORES])]
        rows += [(None, ["building", b["ref_building"], b["test_building"], int(b["matched"]),
                         b["area_ref_m2"], b["area_test_m2"], b["fn_area_m2"], b["fp_area_m2"]]
                  + [b[k] for k in SCORES])
                 for b in summary["per_building"]]
        table = common.write_features(self, parameters, context, OUTPUT_TABLE, common.make_fields(TABLE_FIELDS),
                                      WKB_NOGEOMETRY, common.qgis_crs(None), rows)
        outputs = {OUTPUT_TABLE: table, OUTPUT_HTML: html}
        json_path = self.parameterAsFileOutput(parameters, OUTPUT_JSON, context)
        if json_path:
            with common.core_errors(), atomic_output(json_path) as tmp:
                with open(tmp, "w", encoding="utf-8") as out:
                    json.dump(summary, out, indent=1)
            outputs[OUTPUT_JSON] = json_path
        for key in SCORES + ("n_ref_buildings", "n_matched"):
            outputs[key.upper()] = summary[key]
        return outputs

    def test_rasters(self, parameters, context, feedback, grid, ref_dtm):
        """(test DSM, test mask, test building ids or None) on the reference grid."""
        source = self.parameterAsSource(parameters, common.BUILDINGS, context)
        if source is not None:
            dsm, mask, ids = rasterize_layer(self, parameters, context, feedback, source, grid, ref_dtm)
            return dsm.astype(np.float64), mask, ids
        dsm_r = common.read_raster_parameter(self, parameters, context, TEST_DSM)
        if dsm_r is None:
            raise QgsProcessingException(self.tr("Give the building models or a test DSM to evaluate"))
        dsm = resample_to_grid(dsm_r, grid)
        mask_r = common.read_raster_parameter(self, parameters, context, TEST_MASK)
        if mask_r is None:
            feedback.pushInfo(self.tr("No test mask: buildings are cells {} m above the DTM").format(TEST_HEIGHT_M))
            return dsm, np.nan_to_num(dsm - ref_dtm, nan=0.0) > TEST_HEIGHT_M, None
        return dsm, np.nan_to_num(mask_on_grid(mask_r, grid), nan=0.0) != 0, None

    def shapes(self, parameters, context, feedback):
        """(true, predicted) roof shape per point, or (None, None)."""
        if not self.parameterAsFile(parameters, common.POINTS, context):
            return None, None
        cloud = common.read_points(self, parameters, context, require_crs=False)
        truth_name = self.parameterAsString(parameters, TRUTH_FIELD, context) or "truth_roof_shape"
        missing = [n for n in (truth_name, "roof_shape") if n not in cloud.extra]
        if missing:
            feedback.reportError(self.tr("No roof-shape accuracy: the points lack {}").format(", ".join(missing)))
            return None, None
        return cloud.extra[truth_name], cloud.extra["roof_shape"]


def mask_on_grid(mask: Raster, grid: Raster) -> np.ndarray:
    """Mask values on the grid; NaN where unknown. A nodata of 0 means "no building", not unknown."""
    if mask.nodata is not None and mask.nodata == 0:
        mask = Raster(mask.array, mask.transform, mask.crs_wkt, None)
    return resample_to_grid(mask, grid)


ALGORITHMS = [EvaluateReconstructionAlgorithm]
