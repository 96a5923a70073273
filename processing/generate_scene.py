"""Processing algorithm: Generate synthetic satellite scene (the built-in demo data)."""
from __future__ import annotations

import os

from qgis.core import (
    QgsProcessingOutputFile,
    QgsProcessingOutputRasterLayer,
    QgsProcessingOutputVectorLayer,
    QgsProcessingParameterEnum,
    QgsProcessingParameterFolderDestination,
    QgsProcessingParameterNumber,
)

from ..core.synthetic.layout import SCENE_KINDS
from ..core.synthetic.noise_models import DEFAULT_PRESET, PRESETS
from . import common
from .layers import load_scene_layers


class GenerateSceneAlgorithm(common.RoofReconAlgorithm):
    NAME = "generatescene"
    DISPLAY_NAME = "Generate synthetic satellite scene"
    GROUP = "Demo data"
    GROUP_ID = "demo"
    HELP = ("Writes a synthetic tile that looks like a point cloud made from multi-view satellite images "
            "(correlated height noise, voids, smeared edges, almost no walls, RGB by material) with "
            "buildings of every roof kind (flat, shed, gable, hip, multi-plane, barrel vault, dome), "
            "trees and sloped terrain; an input building mask with realistic errors; and the ground "
            "truth: reference DSM, DTM and building mask rasters, per-point roof shape labels "
            "(extra dimension truth_roof_shape) and the true building outlines. Use it to try the "
            "plugin without data; the same seed always gives the same scene. The noise model names "
            "how the stereo pipeline behaves: legacy (the default: 0.4 m noise, mostly white), sharp (fine "
            "matching window, 7 points/m²), rough (0.25 m white noise, 3.5 points/m²), smooth (wide "
            "matching window rounding ridges and eaves, 0.35 m correlated noise, 4.8 points/m², 8 % voids), "
            "pleiades (calibrated to a Pleiades stereo cloud, 3.8 points/m²), sparse_shadowed and "
            "oblique_walls (facades seen). Density and noise, when set, override the model's. The scene "
            "kind restricts the roof kinds: residential, downtown, stadium, domes, or mixed (all).")

    SIZE = "SIZE"
    DENSITY = "DENSITY"
    NOISE = "NOISE"
    NOISE_MODEL = "NOISE_MODEL"
    SCENE_KIND = "SCENE_KIND"
    OUTPUT_FOLDER = "OUTPUT_FOLDER"

    def initAlgorithm(self, config=None):
        common.add_seed_parameter(self)
        self.addParameter(QgsProcessingParameterNumber(
            self.SIZE, self.tr("Tile size (m)"), QgsProcessingParameterNumber.Double, 300.0,
            minValue=20.0, maxValue=3000.0))
        self.addParameter(QgsProcessingParameterEnum(
            self.NOISE_MODEL, self.tr("Noise model (stereo pipeline)"), list(PRESETS),
            defaultValue=list(PRESETS).index(DEFAULT_PRESET)))
        self.addParameter(QgsProcessingParameterEnum(
            self.SCENE_KIND, self.tr("Scene kind"), list(SCENE_KINDS), defaultValue=0))
        self.addParameter(QgsProcessingParameterNumber(
            self.DENSITY, self.tr("Point density (points per m²; empty: the noise model's)"),
            QgsProcessingParameterNumber.Double, None, optional=True, minValue=0.5, maxValue=50.0))
        self.addParameter(QgsProcessingParameterNumber(
            self.NOISE, self.tr("Height noise RMS (m; empty: the noise model's)"),
            QgsProcessingParameterNumber.Double, None, optional=True, minValue=0.0, maxValue=3.0))
        self.addParameter(QgsProcessingParameterFolderDestination(self.OUTPUT_FOLDER,
                                                                  self.tr("Output folder")))
        self.addOutput(QgsProcessingOutputFile(common.OUTPUT_POINTS, self.tr("Points (LAZ)")))
        self.addOutput(QgsProcessingOutputRasterLayer(common.MASK, self.tr("Building mask")))
        self.addOutput(QgsProcessingOutputRasterLayer("TRUTH_DSM", self.tr("Reference DSM")))
        self.addOutput(QgsProcessingOutputRasterLayer("TRUTH_DTM", self.tr("Reference DTM")))
        self.addOutput(QgsProcessingOutputRasterLayer("TRUTH_MASK", self.tr("Reference building mask")))
        self.addOutput(QgsProcessingOutputVectorLayer("TRUTH_BUILDINGS", self.tr("Reference buildings")))

    def processAlgorithm(self, parameters, context, feedback):
        from ..core.synthetic.scene import generate_scene, write_scene

        folder = self.parameterAsString(parameters, self.OUTPUT_FOLDER, context)
        os.makedirs(folder, exist_ok=True)
        with common.core_errors():
            scene = generate_scene(
                seed=self.parameterAsInt(parameters, common.SEED, context),
                size_m=self.parameterAsDouble(parameters, self.SIZE, context),
                density_per_m2=self._optional_number(parameters, self.DENSITY, context),
                noise_rms_m=self._optional_number(parameters, self.NOISE, context),
                noise_model=list(PRESETS)[self.parameterAsEnum(parameters, self.NOISE_MODEL, context)],
                kind=list(SCENE_KINDS)[self.parameterAsEnum(parameters, self.SCENE_KIND, context)],
                progress=common.core_progress(feedback).part(0.0, 0.8))
            paths = write_scene(scene, folder)
        feedback.pushInfo(self.tr("{} points, {} buildings").format(len(scene.cloud), len(scene.buildings)))
        load_scene_layers(context, paths, scene.crs_wkt)
        return {
            self.OUTPUT_FOLDER: folder,
            common.OUTPUT_POINTS: paths["points"],
            common.MASK: paths["building_mask"],
            "TRUTH_DSM": paths["truth_dsm"],
            "TRUTH_DTM": paths["truth_dtm"],
            "TRUTH_MASK": paths["truth_mask"],
            "TRUTH_BUILDINGS": paths["truth_buildings"],
        }

    def _optional_number(self, parameters, name, context):
        """The number given, or None where the parameter is unset (the noise model decides)."""
        if parameters.get(name) in (None, ""):
            return None
        return self.parameterAsDouble(parameters, name, context)


ALGORITHMS = [GenerateSceneAlgorithm]
