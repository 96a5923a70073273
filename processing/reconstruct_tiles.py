"""Processing algorithm: Reconstruct tiles, many point cloud tiles as one seamless set of buildings
(core/tiles.py), on a Dask LocalCluster of this machine or on an existing Dask cluster."""
from __future__ import annotations

import os

from qgis.core import (
    QgsProcessing,
    QgsProcessingException,
    QgsProcessingParameterBoolean,
    QgsProcessingParameterCrs,
    QgsProcessingParameterFeatureSink,
    QgsProcessingParameterFile,
    QgsProcessingParameterFolderDestination,
    QgsProcessingParameterMultipleLayers,
    QgsProcessingParameterNumber,
    QgsProcessingParameterRasterLayer,
    QgsProcessingParameterString,
)

from . import common
from .build_models import add_model_outputs, write_model_outputs
from .layers import style_model_outputs
from .segment_roof_shapes import model_problem
from ..qgis_compat import FILE_BEHAVIOR_FILE, PARAMETER_ADVANCED, WKB_NOGEOMETRY

TILES = "TILES"
BUFFER = "BUFFER"
RESULTS_FOLDER = "RESULTS_FOLDER"
SCHEDULER = "SCHEDULER"
WORKERS = "WORKERS"
SMOOTH = "SMOOTH"
MODEL = "MODEL"
SUMMARY = "SUMMARY"
SUMMARY_FIELDS = [("tile", str), ("status", str), ("reason", str), ("buildings", int), ("points", int),
                  ("seconds", float)]


class ReconstructTilesAlgorithm(common.RoofReconAlgorithm):
    NAME = "reconstructtiles"
    DISPLAY_NAME = "Reconstruct tiles"
    GROUP = "Pipeline"
    GROUP_ID = "pipeline"
    HELP = ("'Reconstruct buildings' over many point cloud tiles (LAS/LAZ/COPC files, folders of them, or "
            "a .vpc virtual point cloud) as one seamless result: each tile is reconstructed with the points "
            "of its neighbours within the buffer, and keeps the buildings whose footprint centroid lies in "
            "it, so every building appears once, whole, whatever the tile edges. The mask's shift onto the "
            "points, the roughness that tells roofs from trees and the ground's cloth tiles are set once for "
            "the whole mosaic, so a building does not change with the tile it is seen from. Tiles run on a "
            "Dask cluster: by default one worker process per CPU core of this machine, or the workers of "
            "the scheduler given (tcp://host:8786; they must read the tiles at the same paths). Each "
            "finished tile is kept in the results folder: a re-run after a crash or a cancel does only the "
            "rest. A tile that fails is listed in the summary with its reason; the others still finish.")

    REQUIRES = ("CSF", "threadpoolctl", "torch")

    def initAlgorithm(self, config=None):
        self.addParameter(QgsProcessingParameterMultipleLayers(
            TILES, self.tr("Point cloud tiles (LAS/LAZ/COPC files, folders, or a .vpc)"), QgsProcessing.TypeFile))
        self.addParameter(QgsProcessingParameterCrs(
            common.CRS, self.tr("CRS of the tiles (only used when their headers have none)"), optional=True))
        self.addParameter(QgsProcessingParameterRasterLayer(
            common.MASK, self.tr("Building mask covering the tiles (GeoTIFF or VRT; empty: derive one)"),
            optional=True))
        self.addParameter(QgsProcessingParameterNumber(
            BUFFER, self.tr("Buffer of neighbours' points read around each tile (m)"),
            QgsProcessingParameterNumber.Double, 50.0, minValue=0.0, maxValue=1000.0))
        self.addParameter(QgsProcessingParameterBoolean(SMOOTH, self.tr("Smooth and fill roofs"), True))
        self.addParameter(QgsProcessingParameterFile(
            MODEL, self.tr("Roof shape model (.pt; empty: the shipped model)"), behavior=FILE_BEHAVIOR_FILE,
            fileFilter="PyTorch weights (*.pt)", optional=True))
        common.add_seed_parameter(self)
        scheduler = QgsProcessingParameterString(
            SCHEDULER, self.tr("Dask scheduler address (empty: a cluster of this machine's cores)"), optional=True)
        workers = QgsProcessingParameterNumber(
            WORKERS, self.tr("Worker processes of this machine (0: one per CPU core; 1: no cluster)"),
            QgsProcessingParameterNumber.Integer, 0, minValue=0, maxValue=256)
        for p in (scheduler, workers):
            p.setFlags(p.flags() | PARAMETER_ADVANCED)
            self.addParameter(p)
        self.addParameter(QgsProcessingParameterFolderDestination(
            RESULTS_FOLDER, self.tr("Folder of the finished tiles (kept: a re-run does only the rest)")))
        add_model_outputs(self)
        self.addParameter(QgsProcessingParameterFeatureSink(SUMMARY, self.tr("Tiles summary"),
                                                            QgsProcessing.TypeVector))

    def check_inputs(self, parameters, context):
        return model_problem(self.parameterAsFile(parameters, MODEL, context))

    def process(self, parameters, context, feedback):
        from ..core.parallel import cores, dask_client_after
        from ..core.pipeline import PipelineConfig
        from ..core.tiles import (TILE_MODULES, TileJob, find_tiles, merged_results, mosaic_constants,
                                  reconstruct_tiles, tile_crs_wkt)

        tiles = tuple(find_tiles(self.parameterAsFileList(parameters, TILES, context)))
        given = self.parameterAsCrs(parameters, common.CRS, context) if parameters.get(common.CRS) else None
        crs_wkt = tile_crs_wkt(tiles, given.toWkt() if given is not None and given.isValid() else None)
        if not crs_wkt:
            raise QgsProcessingException(self.tr("The tiles have no CRS in their headers: set 'CRS of the tiles'"))
        common.check_metric_crs(crs_wkt, self.tr("The tiles"))
        mask = self.parameterAsRasterLayer(parameters, common.MASK, context)
        mask_path = mask.source() if mask is not None else None
        folder = self.parameterAsString(parameters, RESULTS_FOLDER, context)
        os.makedirs(folder, exist_ok=True)
        progress = common.core_progress(feedback)
        feedback.pushInfo(self.tr("{} tiles; the mosaic's constants from the tiles nearest its centre").format(len(tiles)))
        config = PipelineConfig(seed=self.parameterAsInt(parameters, common.SEED, context),
                                smooth=self.parameterAsBoolean(parameters, SMOOTH, context),
                                roof_shape_model=self.parameterAsFile(parameters, MODEL, context) or None)
        buffer_m = self.parameterAsDouble(parameters, BUFFER, context)

        def constants():
            return mosaic_constants(tiles, mask_path, crs_wkt)

        def run(mosaic, client):
            feedback.pushInfo(self.tr("Mask shift {:.2f}, {:.2f} m; roof/foliage roughness split {:.3f} m").format(
                *mosaic.mask_shift_m, mosaic.roughness_split_m))
            jobs = [TileJob(k, tiles, folder, mask_path, buffer_m, crs_wkt, config, mosaic) for k in range(len(tiles))]
            return jobs, reconstruct_tiles(jobs, client, progress.part(0.05, 0.9))

        address = self.parameterAsString(parameters, SCHEDULER, context).strip()
        workers = self.parameterAsInt(parameters, WORKERS, context) or min(cores(), len(tiles))
        if address or workers > 1:   # the workers start once this process has measured the constants
            with dask_client_after(constants, address or None, workers, TILE_MODULES) as (client, mosaic):
                jobs, summaries = run(mosaic, client)
        else:
            jobs, summaries = run(constants(), None)
        failed = [s for s in summaries if s["status"] == "failed"]
        if len(failed) == len(summaries):
            raise QgsProcessingException(self.tr("Every tile failed; the first: {}").format(failed[0]["reason"]))
        models, faces = merged_results(jobs)
        results = write_model_outputs(self, parameters, context, feedback, [f for f, _ in faces], models,
                                      {f.primitive_id: p for f, p in faces}, crs_wkt)
        results[SUMMARY] = common.write_features(
            self, parameters, context, SUMMARY, common.make_fields(SUMMARY_FIELDS), WKB_NOGEOMETRY,
            common.qgis_crs(None), [(None, [s[name] for name, _ in SUMMARY_FIELDS]) for s in summaries])
        results[RESULTS_FOLDER] = folder
        kept = sum(s["status"] == "kept" for s in summaries)
        feedback.pushInfo(self.tr("{} tiles: {} done, {} kept from an earlier run, {} failed; {} buildings; "
                                  "{:.0f} s of tile work").format(
            len(summaries), len(summaries) - kept - len(failed), kept, len(failed), len(models),
            sum(float(s["seconds"]) for s in summaries)))
        style_model_outputs(context, results)
        return results


ALGORITHMS = [ReconstructTilesAlgorithm]
