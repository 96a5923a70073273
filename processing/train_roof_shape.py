"""Processing algorithm: Train roof shape model (synthesized roofs or your own labelled roofs)."""
from __future__ import annotations

import numpy as np
from qgis.core import (
    QgsProcessingException,
    QgsProcessingOutputNumber,
    QgsProcessingParameterEnum,
    QgsProcessingParameterFile,
    QgsProcessingParameterFileDestination,
    QgsProcessingParameterNumber,
    QgsProcessingParameterString,
)

from . import common
from .segment_roof_shapes import import_roof_shape
from .synthesize_roofs import LABEL_DIMENSION, SOURCES
from ..core.point_cloud import CLUSTER_ID
from ..core.roof_shape.training import POINTS_PER_SAMPLE
from ..qgis_compat import FILE_BEHAVIOR_FILE, PARAMETER_ADVANCED

LABEL_FIELD, N_ROOFS, SOURCE, EPOCHS = "LABEL_FIELD", "N_ROOFS", "SOURCE", "EPOCHS"
BATCH_SIZE, LEARNING_RATE, LR_DECAY, LR_STEP = "BATCH_SIZE", "LEARNING_RATE", "LR_DECAY", "LR_STEP"
VALIDATION_SHARE, INITIAL_MODEL, OUTPUT_MODEL = "VALIDATION_SHARE", "INITIAL_MODEL", "OUTPUT_MODEL"
AVERAGE_LAST = "AVERAGE_LAST"


class TrainRoofShapeAlgorithm(common.RoofReconAlgorithm):
    NAME = "trainroofshape"
    DISPLAY_NAME = "Train roof shape model"
    GROUP = "Roof shape"
    GROUP_ID = "roofshape"
    HELP = ("Trains the per-point roof shape network as the paper did (Adam, learning rate 0.001 times 0.7 "
            "every 20,000 steps, batch 32, cross-entropy, rotation/scaling/translation augmentation) and "
            "writes a .pt weights file with a .json description beside it, for 'Segment roof shapes'. "
            "Training roofs: POINTS with cluster_id and a label dimension (0 flat, 1 sloped, 2 cylindrical, "
            "3 spherical; e.g. the output of 'Synthesize training roofs' or your own labelled roofs), or, "
            "without POINTS, roofs synthesized here. INITIAL_MODEL fine-tunes existing weights. "
            "AVERAGE_LAST (advanced) writes the average of the weights of the last N epochs instead of the "
            "best epoch's: steadier on data unlike the training roofs (the shipped model averages 10 of 20).")

    def initAlgorithm(self, config=None):
        common.add_points_parameter(self, "Labelled training roofs (optional)", optional=True, with_crs=False)
        self.addParameter(QgsProcessingParameterString(
            LABEL_FIELD, self.tr("Label dimension"), LABEL_DIMENSION, optional=True))
        self.addParameter(QgsProcessingParameterNumber(
            N_ROOFS, self.tr("Roofs to synthesize (without POINTS)"), QgsProcessingParameterNumber.Integer, 300,
            minValue=10, maxValue=100000))
        self.addParameter(QgsProcessingParameterEnum(SOURCE, self.tr("Synthesized roof source"), list(SOURCES),
                                                     defaultValue=0))
        self.addParameter(QgsProcessingParameterNumber(
            EPOCHS, self.tr("Epochs"), QgsProcessingParameterNumber.Integer, 10, minValue=1, maxValue=1000))
        self.addParameter(QgsProcessingParameterNumber(
            BATCH_SIZE, self.tr("Batch size"), QgsProcessingParameterNumber.Integer, 32, minValue=2, maxValue=512))
        self.addParameter(QgsProcessingParameterNumber(
            LEARNING_RATE, self.tr("Learning rate"), QgsProcessingParameterNumber.Double, 0.001, minValue=1e-6,
            maxValue=1.0))
        self.addParameter(QgsProcessingParameterNumber(
            LR_DECAY, self.tr("Learning rate decay factor"), QgsProcessingParameterNumber.Double, 0.7,
            minValue=0.01, maxValue=1.0))
        self.addParameter(QgsProcessingParameterNumber(
            LR_STEP, self.tr("Decay every (steps)"), QgsProcessingParameterNumber.Integer, 20000, minValue=1))
        self.addParameter(QgsProcessingParameterNumber(
            VALIDATION_SHARE, self.tr("Share of roofs kept for validation"), QgsProcessingParameterNumber.Double,
            0.1, minValue=0.0, maxValue=0.5))
        self.addParameter(QgsProcessingParameterFile(
            INITIAL_MODEL, self.tr("Model to fine-tune (optional)"), behavior=FILE_BEHAVIOR_FILE,
            fileFilter="PyTorch weights (*.pt)", optional=True))
        average = QgsProcessingParameterNumber(
            AVERAGE_LAST, self.tr("Average the weights of the last N epochs (0: keep the best epoch)"),
            QgsProcessingParameterNumber.Integer, 0, minValue=0, maxValue=1000)
        average.setFlags(average.flags() | PARAMETER_ADVANCED)
        self.addParameter(average)
        common.add_seed_parameter(self)
        self.addParameter(QgsProcessingParameterFileDestination(
            OUTPUT_MODEL, self.tr("Roof shape model"), "PyTorch weights (*.pt)"))
        self.addOutput(QgsProcessingOutputNumber("VAL_ACCURACY", self.tr("Validation accuracy")))

    def processAlgorithm(self, parameters, context, feedback):
        roof_shape = import_roof_shape()
        from ..core.roof_shape.training import roofs_from_labelled_points

        seed = self.parameterAsInt(parameters, common.SEED, context)
        progress = common.core_progress(feedback)
        initial_path = self.parameterAsFile(parameters, INITIAL_MODEL, context)
        with common.core_errors():
            initial = roof_shape.load_roof_shape_model(initial_path) if initial_path else None
        points = initial.points_per_sample if initial else POINTS_PER_SAMPLE
        spec = None  # the synthesis ranges, when the roofs are synthesized
        if parameters.get(common.POINTS):
            cloud = common.read_points(self, parameters, context, require_crs=False)
            label = self.parameterAsString(parameters, LABEL_FIELD, context) or LABEL_DIMENSION
            for name in (CLUSTER_ID, label):
                if name not in cloud.extra:
                    raise QgsProcessingException(self.tr("The training points have no '{}' dimension").format(name))
            with common.core_errors():
                roofs = roofs_from_labelled_points(cloud.xyz, cloud.rgb, cloud.extra[CLUSTER_ID],
                                                   cloud.extra[label], points)
            described = f"labelled points {common.points_path(self, parameters, context)} ({label})"
        else:
            source = SOURCES[self.parameterAsEnum(parameters, SOURCE, context)]
            spec = roof_shape.RoofSynthesisSpec()
            with common.core_errors():
                roofs = roof_shape.synthesize_training_roofs(
                    self.parameterAsInt(parameters, N_ROOFS, context), seed, source, points_per_roof=points,
                    spec=spec)
            described = f"{len(roofs)} synthesized {source} roofs, seed {seed}"
        if len(roofs) < 2:
            raise QgsProcessingException(self.tr("Need at least 2 training roofs, found {}").format(len(roofs)))
        order = np.random.default_rng(seed).permutation(len(roofs))
        n_val = int(round(self.parameterAsDouble(parameters, VALIDATION_SHARE, context) * len(roofs)))
        val = [roofs[i] for i in order[:n_val]]
        train = [roofs[i] for i in order[n_val:]]
        feedback.pushInfo(self.tr("{} training and {} validation roofs").format(len(train), len(val)))
        with common.core_errors():
            model, history = roof_shape.train_roof_shape_model(
                train, val, epochs=self.parameterAsInt(parameters, EPOCHS, context),
                batch_size=self.parameterAsInt(parameters, BATCH_SIZE, context),
                lr=self.parameterAsDouble(parameters, LEARNING_RATE, context),
                lr_decay=self.parameterAsDouble(parameters, LR_DECAY, context),
                lr_step=self.parameterAsInt(parameters, LR_STEP, context), seed=seed, progress=progress,
                points_per_sample=points, initial=initial,
                average_last=self.parameterAsInt(parameters, AVERAGE_LAST, context), synthesis_spec=spec)
            path = self.parameterAsFileOutput(parameters, OUTPUT_MODEL, context)
            roof_shape.save_roof_shape_model(model, path, {"training_data": {"description": described},
                                                           "history": history})
        return {OUTPUT_MODEL: path, "VAL_ACCURACY": model.metadata["training"]["best_val_accuracy"]}


ALGORITHMS = [TrainRoofShapeAlgorithm]
