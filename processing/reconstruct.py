"""Processing algorithm: Reconstruct buildings — the whole pipeline, built from the stage algorithms."""
from __future__ import annotations

from qgis.core import (
    QgsProcessingException,
    QgsProcessingMultiStepFeedback,
    QgsProcessingParameterBoolean,
    QgsProcessingParameterFile,
    QgsProcessingParameterRasterDestination,
    QgsProcessingParameterRasterLayer,
    QgsProcessingUtils,
)

from . import common
from .build_models import CITYJSON, OBJ, add_model_outputs
from .layers import style_model_outputs
from ..qgis_compat import FILE_BEHAVIOR_FILE

SMOOTH = "SMOOTH"
MODEL = "MODEL"


class ReconstructBuildingsAlgorithm(common.RoofReconAlgorithm):
    NAME = "reconstruct"
    DISPLAY_NAME = "Reconstruct buildings"
    GROUP = "Pipeline"
    GROUP_ID = "pipeline"
    HELP = ("The whole RoofRecon pipeline in one run: ground filter and DTM (cloth simulation), building "
            "points and clusters (from the building mask, or a mask derived from the points when none is "
            "given), smoothing and hole filling, per-point roof shape segmentation by the shipped (or "
            "given) network, multi-cue hierarchical RANSAC for planar roofs and RANSAC for curved ones, and "
            "closed 3D building models. Each stage runs with its defaults; run the stage algorithms one by "
            "one (or edit the shipped Graphical Modeler model) to tune them.")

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
        self.addParameter(QgsProcessingParameterRasterDestination(common.OUTPUT_DTM, self.tr("DTM")))
        common.add_points_destination(self, "Labelled points")
        add_model_outputs(self)

    def processAlgorithm(self, parameters, context, feedback):
        import processing

        steps = QgsProcessingMultiStepFeedback(6, feedback)
        seed = self.parameterAsInt(parameters, common.SEED, context)
        points = common.points_path(self, parameters, context)
        crs = parameters.get(common.CRS)

        def temp(name):
            return QgsProcessingUtils.generateTempFilename(name)

        def run(step, algorithm, params):
            steps.setCurrentStep(step)
            if feedback.isCanceled():
                raise QgsProcessingException(self.tr("Canceled: no output was written"))
            steps.pushInfo(self.tr("Step {}/6: {}").format(step + 1, algorithm))
            return processing.run(algorithm, params, context=context, feedback=steps, is_child_algorithm=True)

        ground = run(0, "roofrecon:groundfilter", {
            common.POINTS: points, common.CRS: crs, common.MASK: parameters.get(common.MASK),
            common.OUTPUT_POINTS: temp("ground.laz"),
            common.OUTPUT_DTM: parameters[common.OUTPUT_DTM]})
        dtm = ground[common.OUTPUT_DTM]
        buildings = run(1, "roofrecon:extractbuildings", {
            common.POINTS: ground[common.OUTPUT_POINTS], common.CRS: crs, common.DTM: dtm,
            common.MASK: parameters.get(common.MASK), common.OUTPUT_POINTS: temp("buildings.laz")})
        labelled = buildings[common.OUTPUT_POINTS]
        if self.parameterAsBoolean(parameters, SMOOTH, context):
            labelled = run(2, "roofrecon:smoothroofs", {
                common.POINTS: labelled, common.CRS: crs,
                common.OUTPUT_POINTS: temp("smoothed.laz")})[common.OUTPUT_POINTS]
        shapes = run(3, "roofrecon:segmentroofshapes", {
            common.POINTS: labelled, common.CRS: crs, MODEL: parameters.get(MODEL), common.SEED: seed,
            common.VIEWS: self.parameterAsInt(parameters, common.VIEWS, context),
            common.OUTPUT_POINTS: temp("shapes.laz")})
        fitted = run(4, "roofrecon:fitprimitives", {
            common.POINTS: shapes[common.OUTPUT_POINTS], common.CRS: crs, common.SEED: seed,
            common.OUTPUT_POINTS: parameters[common.OUTPUT_POINTS], common.PRIMITIVES: "TEMPORARY_OUTPUT"})
        models = run(5, "roofrecon:buildmodels", {
            common.POINTS: fitted[common.OUTPUT_POINTS], common.CRS: crs,
            common.PRIMITIVES: fitted[common.PRIMITIVES], common.DTM: dtm,
            common.ROOFS: parameters[common.ROOFS], common.BUILDINGS: parameters[common.BUILDINGS],
            common.FOOTPRINTS: parameters[common.FOOTPRINTS], CITYJSON: parameters.get(CITYJSON),
            OBJ: parameters.get(OBJ)})
        results = {common.OUTPUT_DTM: dtm, common.OUTPUT_POINTS: fitted[common.OUTPUT_POINTS]}
        for key in (common.ROOFS, common.BUILDINGS, common.FOOTPRINTS, CITYJSON, OBJ):
            if models.get(key):
                results[key] = models[key]
        style_model_outputs(context, results)
        return results


ALGORITHMS = [ReconstructBuildingsAlgorithm]
