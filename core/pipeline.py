"""The pipeline, defined once: the paper's stages, their order and defaults, and one function that runs
them in memory with progress and cancel.

Each stage reads and extends one `PipelineState`: the whole point cloud (every point, with the stage
dimensions of point_cloud.STAGE_DIMENSIONS added as the stages go: ground and building classes, cluster_id, roof_shape,
roof_shape_prob, primitive_id; hole-filling points appended and flagged synthetic), the DTM, the
primitives and the models. "Reconstruct buildings", the benchmarks and the Graphical Modeler model
(`scripts/make_pipeline_model.py`, from `STAGES[k].algorithm` and `.inputs`) all chain `STAGES`.
To add a stage: write its function here (state, config, progress), add it to `STAGES` where it
belongs, and give it the Processing algorithm that runs it alone.
"""
from __future__ import annotations

from contextlib import ExitStack, contextmanager, nullcontext
from dataclasses import dataclass, field
from typing import Callable, ContextManager, Dict, List, Optional, Tuple

import numpy as np
from scipy.spatial import cKDTree

from .models.building_model import build_building_models
from .preparation.extraction import extract_building_points
from .preparation.ground_filter import dtm_from_ground, ground_filter, ground_outside_buildings
from .preparation.smoothing import fill_holes, median_filter_heights, moving_least_squares
from .primitives.fitting import fit_roof_primitives, fitted_roof_shape
from .primitives.noise_level import parameters_for_cloud
from .primitives.parameters import RansacParameters
from .roof_shape import load_roof_shape_model, segment_roof_shapes
from .errors import RoofReconError
from .point_cloud import (CLASS_BUILDING, CLASS_GROUND, CLASS_UNCLASSIFIED, CLUSTER_ID, PRIMITIVE_ID, ROOF_SHAPE,
                          ROOF_SHAPE_PROB, PointCloud)
from .parallel import dask_client, map_in_order
from .progress import NO_PROGRESS, Progress
from .raster import Raster

DTM_CELL_M = 0.5          # 'Ground filter and DTM' CELL_SIZE default
# Buildings are fitted and modelled on several worker processes only when there are this many
# building points: below it, starting the workers costs more than it saves.
MIN_POINTS_TO_DISTRIBUTE = 200_000
CHUNKS_PER_WORKER = 6     # runs of buildings per worker: enough that one slow building does not idle the rest
SEEN_CELL_M = 8.0         # cells in which a chunk takes the points of no building (points_of_no_building's)


@dataclass(frozen=True)
class PipelineConfig:
    """What "Reconstruct buildings" lets a user choose; every other parameter is the stage's default."""
    seed: int = 0
    dtm_cell_m: float = DTM_CELL_M
    smooth: bool = True                       # stage 2, smoothing and hole filling
    roof_shape_model: object = None           # a RoofShapeModel or a .pt path; None: the shipped model
    views: int = 1                            # roof shape votes of the cluster turned about z
    threads: Optional[int] = None             # CPU threads of the network (None: torch's setting)
    adapt_to_noise: bool = True               # RANSAC thresholds follow the measured roof noise
    ransac_parameters: Optional[RansacParameters] = None   # stage 5's thresholds (None: the defaults)
    ransac_method: str = "hierarchical"       # stage 5's method (fitting.METHODS: the paper's, or a baseline)
    footprints: Optional[Dict[int, object]] = None   # outlines by building id (shapely), replacing traced ones
    alpha_m: Optional[float] = None           # alpha-shape radius (None: from the point spacing)
    workers: int = 1                          # processes for the per-building stages (Dask LocalCluster)
    location_seeds: bool = False              # seed each building's RANSAC by where it is, not its cluster id
    mask_align_m: float = 3.0                 # largest shift that moves the mask onto the points (0: off)
    ground_tiles_m: Optional[Tuple[float, float]] = None   # (core, margin) of cloth tiles anchored to the core's multiples
    roughness_split_m: Optional[float] = None # roof/foliage roughness split (None: each test's own, from the cloud)


@dataclass
class PipelineState:
    cloud: PointCloud                          # all points, stage dimensions added as the stages run
    mask: Optional[Raster] = None              # the user's building mask, if any
    dtm: Optional[Raster] = None
    ground: Optional[np.ndarray] = None        # (N,) bool of the input points
    extraction: object = None                  # preparation.extraction.BuildingExtraction
    n_input: int = 0                           # points before hole filling appended its own
    roof_noise_m: Optional[float] = None
    ransac_parameters: object = None           # the RansacParameters fitting used
    primitives: List[object] = field(default_factory=list)
    network_roof_shape: Optional[np.ndarray] = None  # stage 4's labels, before the fit's evidence
    faces: List[object] = field(default_factory=list)
    models: List[object] = field(default_factory=list)
    client: object = None                      # the Dask client of the per-building stages, if any
    start_client: Optional[Callable[[], object]] = None   # starts one, when the run may

    @property
    def building_points(self) -> np.ndarray:
        """Indices of the points of a building cluster (cluster_id >= 0)."""
        return np.flatnonzero(self.cloud.dimension(CLUSTER_ID) >= 0)


# -- the stages ------------------------------------------------------------------------------------

def ground_and_dtm(state: PipelineState, config: PipelineConfig, progress: Progress) -> None:
    """Stage 1: cloth-simulation ground (class 2) and a void-filled DTM; with a mask, roofs are no
    ground, and roof edges smeared beside them stay out of the DTM."""
    cloud = state.cloud
    ground = ground_filter(cloud.xyz, progress=progress.part(0.0, 0.8), tiles_m=config.ground_tiles_m)
    terrain = ground
    if state.mask is not None:
        ground = ground_outside_buildings(cloud.xyz, ground, state.mask, margin_m=0.0)
        terrain = ground_outside_buildings(cloud.xyz, ground, state.mask, progress)
    bounds = (*cloud.xyz[:, :2].min(axis=0), *cloud.xyz[:, :2].max(axis=0))
    state.dtm = dtm_from_ground(cloud.xyz[terrain], bounds, config.dtm_cell_m, cloud.crs_wkt)
    state.ground = ground
    cloud.classification = reclassified(cloud.classification, ground, CLASS_GROUND)
    progress.info(f"{int(np.count_nonzero(ground))} of {len(cloud)} points are ground")


def building_clusters(state: PipelineState, config: PipelineConfig, progress: Progress) -> None:
    """Stage 3 (before smoothing, which needs the buildings): points in the mask and above the DTM,
    Euclidean clusters (cluster_id)."""
    found = extract_building_points(state.cloud, state.dtm, state.mask, align_m=config.mask_align_m, progress=progress,
                                    roughness_split_m=config.roughness_split_m)
    state.extraction = found
    cloud = state.cloud
    cloud.classification = reclassified(cloud.classification, found.selected, CLASS_BUILDING)
    state.cloud = cloud.with_dimension(CLUSTER_ID, found.cluster_id)
    state.n_input = len(cloud)
    progress.info(f"{int(np.count_nonzero(found.selected))} building points, "
                  f"{int(found.cluster_id.max()) + 1} clusters")


def smoothing_and_hole_filling(state: PipelineState, config: PipelineConfig, progress: Progress) -> None:
    """Stage 2: moving least squares and a median filter on the building points, then hole filling."""
    cloud = state.cloud
    roof = state.building_points
    ids = cloud.extra[CLUSTER_ID]
    chunks = building_chunks(ids, state)
    if not chunks:
        xyz = moving_least_squares(cloud.xyz[roof], cluster_id=ids[roof], progress=progress.part(0.0, 0.6))
        xyz = median_filter_heights(xyz, cluster_id=ids[roof], progress=progress.part(0.6, 0.8))
        new_xyz, new_ids = fill_holes(xyz, cluster_id=ids[roof], return_cluster_id=True,
                                      progress=progress.part(0.8, 1.0))
    else:
        # runs of buildings on the workers, in two rounds: each filter's frame is the mean of all its input
        runs = np.concatenate(chunks)
        origin = cloud.xyz[roof].mean(axis=0)
        smoothed = map_in_order(state.client, moving_least_squares_run,
                                [(cloud.xyz[sel], ids[sel], origin) for sel in chunks], progress.part(0.0, 0.6))
        in_place = np.empty((len(cloud), 3))
        in_place[runs] = np.concatenate(smoothed)
        origin = in_place[roof].mean(axis=0)            # summed in the serial run's order
        done = map_in_order(state.client, median_and_holes_run,
                            [(xyz, ids[sel], origin) for xyz, sel in zip(smoothed, chunks)], progress.part(0.6, 1.0))
        in_place[runs] = np.concatenate([d[0] for d in done])
        xyz = in_place[roof]
        new_xyz = np.concatenate([d[1] for d in done])
        new_ids = np.concatenate([d[2] for d in done])
    smoothed = cloud.xyz.copy()
    smoothed[roof] = xyz
    cloud.xyz = smoothed
    state.cloud = with_filled_points(cloud, roof, new_xyz, new_ids)
    progress.info(f"{len(roof)} roof points smoothed, {len(new_xyz)} points added in holes")


def roof_shapes(state: PipelineState, config: PipelineConfig, progress: Progress) -> None:
    """Stage 4: roof_shape and roof_shape_prob of every building point by the network."""
    model = config.roof_shape_model
    if model is None or isinstance(model, str):
        model = load_roof_shape_model(model)
    cloud = state.cloud
    shape, prob = segment_roof_shapes(cloud.xyz, cloud.extra[CLUSTER_ID], cloud.rgb, model=model,
                                      seed=config.seed, threads=config.threads, views=config.views,
                                      progress=progress)
    state.cloud = cloud.with_dimension(ROOF_SHAPE, shape).with_dimension(ROOF_SHAPE_PROB, prob)


def roof_primitives(state: PipelineState, config: PipelineConfig, progress: Progress) -> None:
    """Stage 5: multi-cue hierarchical RANSAC (planes), RANSAC (cylinders, spheres); primitive_id."""
    cloud = state.cloud
    params = config.ransac_parameters or RansacParameters()
    if config.adapt_to_noise:
        params, state.roof_noise_m = parameters_for_cloud(params, cloud.xyz, cloud.extra[CLUSTER_ID],
                                                          cloud.extra[ROOF_SHAPE], config.seed)
        progress.info(f"Roof noise {state.roof_noise_m:.3f} m: inlier threshold {params.distance_threshold_m:.2f} m, "
                      f"distance sigma {params.sigma_dis_m:.2f} m, plane MSE {params.max_plane_mse_m2:.4f} m²")
    state.ransac_parameters = params
    ids = cloud.extra[CLUSTER_ID]
    keys = location_keys(cloud.xyz, ids) if config.location_seeds else None
    chunks = building_chunks(ids, state)
    prob = cloud.extra.get(ROOF_SHAPE_PROB)
    if not chunks:
        primitive_id, state.primitives = fit_roof_primitives(
            cloud.xyz, ids, cloud.extra[ROOF_SHAPE], cloud.rgb, params=params, seed=config.seed,
            method=config.ransac_method, progress=progress, building_keys=keys, roof_shape_prob=prob)
    else:
        jobs = [(cloud.xyz[sel], ids[sel], cloud.extra[ROOF_SHAPE][sel], None if cloud.rgb is None else cloud.rgb[sel],
                 params, config.seed, config.ransac_method, keys, None if prob is None else prob[sel]) for sel in chunks]
        primitive_id = np.full(len(cloud), -1, np.int32)
        state.primitives = []
        for sel, (local_id, found) in zip(chunks, map_in_order(state.client, _fit_chunk, jobs, progress)):
            # the ids a serial run gives: each building's seed is its own, runs are in building order
            offset = len(state.primitives)
            primitive_id[sel] = np.where(local_id >= 0, local_id + offset, -1)
            for p in found:
                p.primitive_id += offset
            state.primitives += found
    state.network_roof_shape = cloud.extra[ROOF_SHAPE]
    state.cloud = cloud.with_dimension(PRIMITIVE_ID, primitive_id).with_dimension(
        ROOF_SHAPE, fitted_roof_shape(cloud.extra[ROOF_SHAPE], primitive_id, state.primitives))
    progress.info(f"{len(state.primitives)} primitives")


def building_models(state: PipelineState, config: PipelineConfig, progress: Progress) -> None:
    """Stage 6: roof boundaries and topology, closed LoD1.2 / 1.3 / 2.2 solids. Every point goes in: the
    ground seen in a hole of a footprint tells a courtyard from a void of the matching."""
    cloud = state.cloud
    ids, pid = cloud.dimension(CLUSTER_ID), cloud.dimension(PRIMITIVE_ID)
    chunks = building_chunks(ids, state)
    if not chunks:
        state.faces, state.models = build_building_models(
            cloud.xyz, ids, pid, state.primitives, state.dtm, footprints=config.footprints, alpha_m=config.alpha_m,
            progress=progress)
    else:
        dtm = state.client.scatter(state.dtm, broadcast=True)
        jobs = []
        starts = [-np.inf] + [ids[sel].min() for sel in chunks[1:]] + [np.inf]   # ranges that tile the ids
        unclaimed = unclaimed_cells(cloud.xyz, ids)
        for sel, lo, hi in zip(chunks, starts[:-1], starts[1:]):
            with_seen = np.concatenate([sel, seen_from(cloud.xyz, ids, sel, unclaimed)])
            jobs.append((cloud.xyz[with_seen], ids[with_seen], pid[with_seen],
                         [p for p in state.primitives if lo <= p.building_id < hi], dtm,
                         {b: f for b, f in (config.footprints or {}).items() if lo <= b < hi} or None, config.alpha_m))
        state.faces, state.models = [], []
        for faces, models in map_in_order(state.client, build_building_models, jobs, progress):
            state.faces += faces
            state.models += models
    counts = {s: sum(m.status == s for m in state.models) for s in ("ok", "fallback", "failed")}
    progress.info(f"{len(state.models)} buildings: {counts['ok']} LoD2.2, {counts['fallback']} fallback, "
                  f"{counts['failed']} failed; {len(state.faces)} roof faces")


@dataclass(frozen=True)
class Stage:
    key: str                     # a child id in the Graphical Modeler model
    name: str                    # what the log says
    run: Callable[[PipelineState, PipelineConfig, Progress], None]
    weight: float                # share of the progress bar (about its share of the time)
    algorithm: str               # the Processing algorithm that runs this stage alone
    inputs: Tuple[Tuple[str, str], ...]   # (its parameter, "points" / "mask" / "seed" or "stage key.OUTPUT")
    results: Tuple[Tuple[str, str], ...] = ()   # (its output, title): what the pipeline hands the user


STAGES: Tuple[Stage, ...] = (
    Stage("ground_filter", "Ground filter and DTM", ground_and_dtm, 0.15, "roofrecon:groundfilter",
          (("POINTS", "points"), ("MASK", "mask")), (("OUTPUT_DTM", "DTM"),)),
    Stage("building_points", "Extract building points", building_clusters, 0.07, "roofrecon:extractbuildings",
          (("POINTS", "ground_filter.OUTPUT_POINTS"), ("DTM", "ground_filter.OUTPUT_DTM"), ("MASK", "mask"))),
    Stage("smoothing", "Smooth and fill roofs", smoothing_and_hole_filling, 0.1, "roofrecon:smoothroofs",
          (("POINTS", "building_points.OUTPUT_POINTS"),)),
    Stage("roof_shapes", "Segment roof shapes", roof_shapes, 0.13, "roofrecon:segmentroofshapes",
          (("POINTS", "smoothing.OUTPUT_POINTS"), ("SEED", "seed"))),
    Stage("primitives", "Fit roof primitives", roof_primitives, 0.3, "roofrecon:fitprimitives",
          (("POINTS", "roof_shapes.OUTPUT_POINTS"), ("SEED", "seed")), (("OUTPUT_POINTS", "Labelled points"),)),
    Stage("models", "Build 3D models", building_models, 0.25, "roofrecon:buildmodels",
          (("POINTS", "primitives.OUTPUT_POINTS"), ("PRIMITIVES", "primitives.PRIMITIVES"),
           ("DTM", "ground_filter.OUTPUT_DTM")),
          (("ROOFS", "Roof faces"), ("BUILDINGS", "Buildings"), ("FOOTPRINTS", "Footprints"), ("CITYJSON", "CityJSON"))),
)


def stages_for(config: PipelineConfig) -> Tuple[Stage, ...]:
    """The stages `config` runs (config.smooth = False skips smoothing and hole filling)."""
    return tuple(s for s in STAGES if config.smooth or s.key != "smoothing")


def reconstruct_buildings(cloud: PointCloud, mask: Optional[Raster] = None,
                          config: PipelineConfig = PipelineConfig(), progress: Progress = NO_PROGRESS,
                          stage_context: Optional[Callable[[Stage], ContextManager]] = None) -> PipelineState:
    """Every stage in order on one cloud, in memory (the input cloud is not changed). Raises Canceled
    between and inside stages when the user stops; `stage_context(stage)` wraps each stage (the
    benchmarks time it)."""
    state = PipelineState(cloud.subset(slice(None)), mask, n_input=len(cloud))
    return run_stages(state, config, stages_for(config), progress, stage_context)


def run_stages(state: PipelineState, config: PipelineConfig, stages: Tuple[Stage, ...],
               progress: Progress = NO_PROGRESS,
               stage_context: Optional[Callable[[Stage], ContextManager]] = None) -> PipelineState:
    """`stages` (a run of STAGES, e.g. from primitives on for a state with known roof shapes) on `state`."""
    total = sum(s.weight for s in stages)
    done = 0.0
    with _client_for(state, config, progress):
        for k, stage in enumerate(stages):
            progress.check()
            progress.info(f"Step {k + 1}/{len(stages)}: {stage.name}")
            with stage_context(stage) if stage_context else nullcontext():
                stage.run(state, config, progress.part(done / total, (done + stage.weight) / total))
            done += stage.weight
    progress.update(1.0)
    return state


@contextmanager
def _client_for(state: PipelineState, config: PipelineConfig, progress: Progress):
    """Lets the per-building stages start a LocalCluster of config.workers processes the first time
    they have enough points to gain from it (state.start_client), and closes it when the run ends."""
    with ExitStack() as stack:
        def start():
            if state.client is None:
                try:
                    state.client = stack.enter_context(dask_client(workers=config.workers))
                except RoofReconError as exc:   # no Dask here: the same result, on one core
                    state.start_client = None
                    progress.info(f"{exc}; the buildings are processed one after the other")
            return state.client

        if config.workers > 1 and state.client is None:
            state.start_client = start
        try:
            yield
        finally:
            state.start_client = None
            state.client = None


def stages_from(key: str) -> Tuple[Stage, ...]:
    """STAGES from the one named `key` on."""
    keys = [s.key for s in STAGES]
    if key not in keys:
        raise KeyError(f"no stage {key!r}; the stages are {keys}")
    return STAGES[keys.index(key):]


# -- small helpers of the stages ------------------------------------------------------------------

def moving_least_squares_run(xyz, cluster_id, origin):
    """Stage 2's smoothing of a run of buildings, on a worker."""
    return moving_least_squares(xyz, cluster_id=cluster_id, origin=origin)


def median_and_holes_run(xyz, cluster_id, origin):
    """Stage 2's median filter and hole filling of a run of buildings, on a worker."""
    xyz = median_filter_heights(xyz, cluster_id=cluster_id, origin=origin)
    new_xyz, new_ids = fill_holes(xyz, cluster_id=cluster_id, return_cluster_id=True)
    return xyz, new_xyz, new_ids


def _fit_chunk(xyz, cluster_id, roof_shape, rgb, params, seed, method, keys, prob):
    """fit_roof_primitives of a run of buildings, on a worker (a module-level function: it is pickled)."""
    return fit_roof_primitives(xyz, cluster_id, roof_shape, rgb, params=params, seed=seed, method=method,
                               building_keys=keys, roof_shape_prob=prob)


def location_keys(xyz: np.ndarray, cluster_id: np.ndarray) -> Dict[int, int]:
    """{cluster id: a key from the millimetre coordinates of its first point}: the same building gets
    the same key whichever tile it was numbered in (points come in a canonical order there)."""
    members = np.flatnonzero(cluster_id >= 0)
    ids, first = np.unique(cluster_id[members], return_index=True)
    mm = np.round(xyz[members[first]] * 1000.0).astype(np.int64)
    key = (mm[:, 0] * 73856093) ^ (mm[:, 1] * 19349663) ^ (mm[:, 2] * 83492791)
    return {int(c): int(k) for c, k in zip(ids, key % (2 ** 31))}


def building_chunks(cluster_id: np.ndarray, state: PipelineState) -> List[np.ndarray]:
    """Point indices of runs of consecutive building ids with about equal numbers of points, one run
    per task of the state's Dask client (started here if need be); [] when the run has none or there
    are too few building points."""
    members = np.flatnonzero(cluster_id >= 0)
    if len(members) < MIN_POINTS_TO_DISTRIBUTE or (state.client is None and state.start_client is None):
        return []
    if state.client is None and state.start_client() is None:
        return []
    n_workers = max(len(state.client.scheduler_info().get("workers", {})), 1)
    counts = np.bincount(cluster_id[members])
    n_runs = min(CHUNKS_PER_WORKER * n_workers, len(counts))
    # run k ends at the building where the cumulative count passes k/n of the points
    ends = np.unique(np.searchsorted(np.cumsum(counts), np.arange(1, n_runs) * len(members) / n_runs))
    run_of_building = np.searchsorted(ends, np.arange(len(counts)), side="right")
    run = run_of_building[cluster_id[members]]
    order = np.argsort(run, kind="stable")
    return [part for part in np.split(members[order], np.cumsum(np.bincount(run))[:-1]) if len(part)]


def unclaimed_cells(xyz: np.ndarray, cluster_id: np.ndarray) -> Tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """The points of no building, each one's SEEN_CELL_M cell as a flat index into seen_from's grid,
    the grid's origin and (columns, rows): the same for every run of buildings, so made once (each
    run's seen_from would otherwise go over the millions of ground points again)."""
    other = np.flatnonzero(cluster_id < 0)
    origin = xyz[:, :2].min(axis=0) if len(xyz) else np.zeros(2)
    shape = (np.floor((xyz[:, :2].max(axis=0) - origin) / SEEN_CELL_M).astype(np.int64) + 1 if len(xyz)
             else np.ones(2, np.int64))
    cell = np.floor((xyz[other, :2] - origin) / SEEN_CELL_M).astype(np.int64)
    return other, cell[:, 1] * (shape[0] + 1) + cell[:, 0], origin, shape


def seen_from(xyz: np.ndarray, cluster_id: np.ndarray, building_points: np.ndarray,
              unclaimed: Optional[Tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]] = None) -> np.ndarray:
    """Indices of the points of no building in the SEEN_CELL_M cells that the boxes of these building
    points' buildings touch: all that points_of_no_building can return for them. `unclaimed`:
    unclaimed_cells of the cloud, when the caller has it."""
    other, cell, origin, shape = unclaimed_cells(xyz, cluster_id) if unclaimed is None else unclaimed
    if len(other) == 0 or len(building_points) == 0:
        return other[:0]
    ids = cluster_id[building_points]
    order = np.argsort(ids, kind="stable")
    starts = np.flatnonzero(np.r_[True, ids[order][1:] != ids[order][:-1]])
    xy = xyz[building_points[order], :2]
    lo = np.minimum.reduceat(xy, starts, axis=0)
    hi = np.maximum.reduceat(xy, starts, axis=0)
    c0, c1 = np.floor((lo - origin) / SEEN_CELL_M).astype(np.int64), np.floor((hi - origin) / SEEN_CELL_M).astype(np.int64)
    covered = np.zeros((shape[1] + 1, shape[0] + 1), np.int32)    # box corners as a 2D difference array
    np.add.at(covered, (c0[:, 1], c0[:, 0]), 1)
    np.add.at(covered, (c0[:, 1], c1[:, 0] + 1), -1)
    np.add.at(covered, (c1[:, 1] + 1, c0[:, 0]), -1)
    np.add.at(covered, (c1[:, 1] + 1, c1[:, 0] + 1), 1)
    covered = covered.cumsum(axis=0).cumsum(axis=1) > 0
    return other[covered.ravel().take(cell)]


def reclassified(classes: np.ndarray, selected: np.ndarray, cls: int) -> np.ndarray:
    """`cls` for the selected points; points that had `cls` and are no longer selected become unclassified."""
    out = classes.copy()
    out[(out == cls) & ~selected] = CLASS_UNCLASSIFIED
    out[selected] = cls
    return out


def with_filled_points(cloud: PointCloud, roof: np.ndarray, new_xyz: np.ndarray, new_ids: np.ndarray) -> PointCloud:
    """The cloud plus hole-filling points: flagged synthetic, class building, their cluster id,
    colour and other attributes taken from the nearest roof point."""
    if len(new_xyz) == 0:
        return cloud
    origin = cloud.xyz[roof, :2].min(axis=0)
    _, nearest = cKDTree(cloud.xyz[roof, :2] - origin).query(new_xyz[:, :2] - origin)
    source = cloud.subset(roof[nearest])
    source.xyz = new_xyz
    source.classification = np.full(len(new_xyz), CLASS_BUILDING, np.uint8)
    source.synthetic = np.ones(len(new_xyz), bool)
    if CLUSTER_ID in cloud.extra:
        source.extra[CLUSTER_ID] = new_ids.astype(np.int32)
    return PointCloud.concatenate([cloud, source])
