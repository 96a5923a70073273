"""Processing algorithm: Reconstruct buildings, the whole pipeline of core/pipeline.py in one process."""
from __future__ import annotations

from qgis.core import (
    QgsProcessingException,
    QgsProcessingParameterBoolean,
    QgsProcessingParameterFile,
    QgsProcessingParameterNumber,
    QgsProcessingParameterRasterDestination,
    QgsProcessingParameterRasterLayer,
)

from . import common
from .build_models import add_model_outputs, primitive_params, write_model_outputs
from .layers import load_labelled_points, style_model_outputs
from .segment_roof_shapes import model_problem
from ..qgis_compat import FILE_BEHAVIOR_FILE, PARAMETER_ADVANCED

SMOOTH = "SMOOTH"
MODEL = "MODEL"
WORKERS = "WORKERS"


class ReconstructBuildingsAlgorithm(common.RoofReconAlgorithm):
    NAME = "reconstruct"
    DISPLAY_NAME = "Reconstruct buildings"
    GROUP = "Pipeline"
    GROUP_ID = "pipeline"
    HELP = ("The whole RoofRecon pipeline in one run: ground filter and DTM (cloth simulation), building "
            "points and clusters (from the building mask, or a mask derived from the points when none is "
            "given), smoothing and hole filling, per-point roof shape segmentation by the shipped (or "
            "given) network, multi-cue hierarchical RANSAC for planar roofs and RANSAC for curved ones, and "
            "closed 3D building models. The stages run in memory, one after the other, and the outputs "
            "are written at the end, so a failed or canceled run leaves none of them. WORKERS (advanced) "
            "spreads smoothing, primitives and models of a large cloud over that many Dask worker "
            "processes, with the same result as one; on a 2-core machine they cost more than they save, "
            "so the default is one process (for many tiles, use 'Reconstruct tiles'). Each stage runs with "
            "its defaults; run the stage algorithms one by one (or edit the shipped Graphical Modeler "
            "model) to tune them.")

    def initAlgorithm(self, config=None):
        common.add_points_parameter(self)
        self.addParameter(QgsProcessingParameterRasterLayer(
            common.MASK, self.tr("Building mask (empty: derive one from the points)"), optional=True))
        self.addParameter(QgsProcessingParameterBoolean(SMOOTH, self.tr("Smooth and fill roofs"), True))
        self.addParameter(QgsProcessingParameterFile(
            MODEL, self.tr("Roof shape model (.pt; empty: the shipped model)"), behavior=FILE_BEHAVIOR_FILE,
            fileFilter="PyTorch weights (*.pt)", optional=True))
        common.add_seed_parameter(self)
        common.add_views_parameter(self)
        workers = QgsProcessingParameterNumber(
            WORKERS, self.tr("Worker processes for the per-building stages (1: this process; 0: one per CPU core)"),
            QgsProcessingParameterNumber.Integer, 1, minValue=0, maxValue=256)
        workers.setFlags(workers.flags() | PARAMETER_ADVANCED)
        self.addParameter(workers)
        self.addParameter(QgsProcessingParameterRasterDestination(common.OUTPUT_DTM, self.tr("DTM")))
        common.add_points_destination(self, "Labelled points")
        add_model_outputs(self)

    REQUIRES = ("CSF", "threadpoolctl", "torch")

    def check_inputs(self, parameters, context):
        return model_problem(self.parameterAsFile(parameters, MODEL, context))

    def process(self, parameters, context, feedback):
        from ..core.pipeline import PipelineConfig, reconstruct_buildings
        from ..core.roof_shape import load_roof_shape_model

        cloud = common.read_points(self, parameters, context, feedback=feedback)
        mask = common.read_raster_parameter(self, parameters, context, common.MASK)
        if mask is not None:
            common.check_raster(self, cloud, mask, self.tr("building mask"), feedback)
            common.check_mask_selects(self, cloud, mask)
        model = load_roof_shape_model(self.parameterAsFile(parameters, MODEL, context) or None)
        config = PipelineConfig(seed=self.parameterAsInt(parameters, common.SEED, context),
                                smooth=self.parameterAsBoolean(parameters, SMOOTH, context),
                                roof_shape_model=model, views=self.parameterAsInt(parameters, common.VIEWS, context),
                                threads=common.cpu_threads(),
                                workers=self.parameterAsInt(parameters, WORKERS, context) or common.cpu_threads())
        # One process, in memory: the stages hand their arrays on, and each output is written once, at
        # the end, all or nothing (common.RoofReconAlgorithm).
        state = reconstruct_buildings(cloud, mask, config, common.core_progress(feedback).part(0.0, 0.95))
        if not state.models:
            raise QgsProcessingException(self.tr(
                "No building found: {} of {} points are building points (above the DTM{})").format(
                len(state.building_points), len(cloud), self.tr(" and in the mask") if mask is not None else ""))
        results = {
            common.OUTPUT_DTM: common.write_raster_output(
                state.dtm, self.parameterAsOutputLayer(parameters, common.OUTPUT_DTM, context), self.outputs),
            common.OUTPUT_POINTS: common.write_points(
                state.cloud, self.parameterAsFileOutput(parameters, common.OUTPUT_POINTS, context), self.outputs)}
        results.update(write_model_outputs(self, parameters, context, feedback, state.faces, state.models,
                                           primitive_params(state.primitives), state.cloud.crs_wkt))
        style_model_outputs(context, results)
        load_labelled_points(context, feedback, results[common.OUTPUT_POINTS])
        return results


ALGORITHMS = [ReconstructBuildingsAlgorithm]
