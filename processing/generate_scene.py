"""Processing algorithm: Generate synthetic satellite scene (the built-in demo data)."""
from __future__ import annotations

import os

from qgis.core import (
    QgsProcessingOutputFile,
    QgsProcessingOutputRasterLayer,
    QgsProcessingOutputVectorLayer,
    QgsProcessingParameterFolderDestination,
    QgsProcessingParameterNumber,
)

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
            "plugin without data; the same seed always gives the same scene.")

    SIZE = "SIZE"
    DENSITY = "DENSITY"
    NOISE = "NOISE"
    OUTPUT_FOLDER = "OUTPUT_FOLDER"

    def initAlgorithm(self, config=None):
        common.add_seed_parameter(self)
        self.addParameter(QgsProcessingParameterNumber(
            self.SIZE, self.tr("Tile size (m)"), QgsProcessingParameterNumber.Double, 300.0,
            minValue=20.0, maxValue=3000.0))
        self.addParameter(QgsProcessingParameterNumber(
            self.DENSITY, self.tr("Point density (points per m²)"), QgsProcessingParameterNumber.Double,
            6.0, minValue=0.5, maxValue=50.0))
        self.addParameter(QgsProcessingParameterNumber(
            self.NOISE, self.tr("Height noise RMS (m)"), QgsProcessingParameterNumber.Double, 0.4,
            minValue=0.0, maxValue=3.0))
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
                density_per_m2=self.parameterAsDouble(parameters, self.DENSITY, context),
                noise_rms_m=self.parameterAsDouble(parameters, self.NOISE, context),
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


ALGORITHMS = [GenerateSceneAlgorithm]
