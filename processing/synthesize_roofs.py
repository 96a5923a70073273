"""Processing algorithm: Synthesize training roofs (the paper's section 3.3)."""
from __future__ import annotations

import numpy as np
from qgis.core import QgsProcessingParameterEnum, QgsProcessingParameterNumber

from . import common
from ..core.point_cloud import CLASS_BUILDING, CLUSTER_ID, PointCloud

SOURCES = ("realistic", "standard")
N_ROOFS, SOURCE, POINTS_PER_ROOF = "N_ROOFS", "SOURCE", "POINTS_PER_ROOF"
LABEL_DIMENSION = "truth_roof_shape"
ROOF_SPACING_M = 100.0   # roofs laid out on a grid this far apart, so clusters never touch


def roofs_to_cloud(roofs, crs_wkt=None) -> PointCloud:
    """Synthesized roofs as one cloud: cluster_id = roof number, truth_roof_shape = label."""
    cols = max(int(np.ceil(np.sqrt(len(roofs)))), 1)
    xyz, rgb, cid, lab = [], [], [], []
    for i, (pts, colour, labels) in enumerate(roofs):
        xyz.append(pts + [ROOF_SPACING_M * (i % cols), ROOF_SPACING_M * (i // cols), 20.0])
        rgb.append(colour if colour is not None else np.full((len(pts), 3), 0.5, np.float32))
        cid.append(np.full(len(pts), i, np.int32))
        lab.append(labels)
    if not roofs:
        return PointCloud(np.zeros((0, 3)), crs_wkt=crs_wkt)
    n = sum(len(p) for p in xyz)
    return PointCloud(np.concatenate(xyz), np.concatenate(rgb), np.full(n, CLASS_BUILDING, np.uint8), None,
                      {CLUSTER_ID: np.concatenate(cid), LABEL_DIMENSION: np.concatenate(lab)}, crs_wkt)


class SynthesizeRoofsAlgorithm(common.RoofReconAlgorithm):
    NAME = "synthesizeroofs"
    DISPLAY_NAME = "Synthesize training roofs"
    GROUP = "Roof shape"
    GROUP_ID = "roofshape"
    HELP = ("Writes labelled complex roofs (1 to 3 simple roofs each) for training the roof shape model. "
            "Realistic: flat roof patches with satellite-stereo noise (and the flat clusters of POINTS, if "
            "given: roofs you picked as flat) are bent into cylinders and spheres, z' = z - h0 + g(x, y), "
            "keeping their own noise, or tilted into sloped planes; flat roofs keep HVAC boxes and parapets; "
            "trees and smeared edges are added. Standard: the paper's baseline, ideal shapes plus Gaussian "
            "noise. Each roof is a cluster (cluster_id) with its label in truth_roof_shape "
            "(0 flat, 1 sloped, 2 cylindrical, 3 spherical).")

    def initAlgorithm(self, config=None):
        common.add_points_parameter(self, "Flat roofs to bend (clusters with cluster_id; optional)",
                                    optional=True)
        self.addParameter(QgsProcessingParameterNumber(
            N_ROOFS, self.tr("Number of roofs"), QgsProcessingParameterNumber.Integer, 300, minValue=1,
            maxValue=100000))
        self.addParameter(QgsProcessingParameterEnum(SOURCE, self.tr("Roof source"), list(SOURCES), defaultValue=0))
        self.addParameter(QgsProcessingParameterNumber(
            POINTS_PER_ROOF, self.tr("Points per roof (at most)"), QgsProcessingParameterNumber.Integer, 512,
            minValue=64, maxValue=16384))
        common.add_seed_parameter(self)
        common.add_points_destination(self, "Training roofs")

    def process(self, parameters, context, feedback):
        from ..core.roof_shape.synthesis import synthesize_training_roofs

        patches, crs_wkt = None, None
        if parameters.get(common.POINTS):
            cloud = common.read_points(self, parameters, context, require_crs=False)
            crs_wkt = cloud.crs_wkt
            if CLUSTER_ID in cloud.extra:
                cid = cloud.extra[CLUSTER_ID]
                patches = [(cloud.xyz[cid == c] - cloud.xyz[cid == c].mean(axis=0),
                            None if cloud.rgb is None else cloud.rgb[cid == c])
                           for c in np.unique(cid[cid >= 0]) if (cid == c).sum() >= 100]
        with common.core_errors():
            roofs = synthesize_training_roofs(
                self.parameterAsInt(parameters, N_ROOFS, context),
                self.parameterAsInt(parameters, common.SEED, context),
                SOURCES[self.parameterAsEnum(parameters, SOURCE, context)], flat_patches=patches or None,
                points_per_roof=self.parameterAsInt(parameters, POINTS_PER_ROOF, context))
        feedback.setProgress(80)
        out = common.write_points(roofs_to_cloud(roofs, crs_wkt),
                                  self.parameterAsFileOutput(parameters, common.OUTPUT_POINTS, context),
                                  self.outputs)
        return {common.OUTPUT_POINTS: out}


ALGORITHMS = [SynthesizeRoofsAlgorithm]
