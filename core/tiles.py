"""Many tiles as one seamless result: each tile is reconstructed with the points of its neighbours
within a buffer, and keeps the buildings whose footprint centroid it owns, so that every building
appears once and does not depend on where the tile edges fall. Tiles run as Dask tasks (a
LocalCluster here, or any scheduler); a finished tile's buildings are kept as JSON beside the others,
so a re-run after a crash or a cancel does only the rest.

Not a stage: it runs the pipeline of core/pipeline.py on each tile.
"""
from __future__ import annotations

import glob
import hashlib
import json
import os
import time
from collections import OrderedDict
from dataclasses import asdict, dataclass, replace
from typing import Dict, List, Optional, Sequence, Tuple

import numpy as np

from .errors import Canceled, RoofReconError
from .io.model_records import read_tile_models, write_tile_models
from .io.point_cloud_io import las_crs_wkt, read_point_cloud
from .pipeline import STAGES, PipelineConfig, PipelineState, run_stages
from .preparation.mask_refinement import shifted
from .point_cloud import PointCloud
from .progress import NO_PROGRESS, Progress
from .raster import Raster

BUFFER_M = 50.0              # neighbours' points read around a tile: more than half the widest building
MOSAIC_SAMPLE_TILES = 4      # tiles (nearest the mosaic's centre) whose points give the mosaic's constants
# Cloth tiles anchored to a global grid: a tile's ground is computed from every point of each cloth
# tile its buffer touches (core and margin, and GROUND_READ_EXTRA_M more for the low-outlier window),
# so it is the ground an uncut run gives.
GROUND_TILES_M = (200.0, 50.0)
GROUND_READ_EXTRA_M = 10.0
# Decompressed tiles a process keeps, least recently used dropped first: a tile's run reads every
# tile its ground area meets (9 of 16 for the 250 m tiles of bench_tiles: 100 reads of 16 files), and
# decompressing one (lazrs, on every core) is 0.27 s of CPU per 370 k points.
TILE_CACHE_MB = 512.0
TILE_SUFFIXES = (".las", ".laz")
# What a tile's task imports (laspy, rasterio and torch inside the functions that need them): the
# workers load it as they start, before the first tile (parallel.dask_client_after).
TILE_MODULES = (__name__, "laspy", "rasterio", "torch")
RESULT_SUFFIX = ".tile.json"
Bounds = Tuple[float, float, float, float]   # xmin, ymin, xmax, ymax


@dataclass(frozen=True)
class Tile:
    path: str
    bounds: Bounds
    points: int = 0      # in its header (0: not known)

    @property
    def name(self) -> str:
        return os.path.basename(self.path)


def read_tile(path: str) -> Tile:
    """The tile's xy extent and number of points from its LAS/LAZ/COPC header, without reading the points."""
    import laspy

    try:
        with laspy.open(path) as reader:
            lo, hi, count = reader.header.mins, reader.header.maxs, reader.header.point_count
    except Exception as exc:  # laspy raises many types for files that are not LAS
        raise RoofReconError(f"Tile {path} is not a readable LAS/LAZ file: {exc}") from exc
    return Tile(path, (float(lo[0]), float(lo[1]), float(hi[0]), float(hi[1])), int(count))


def find_tiles(sources: Sequence[str]) -> List[Tile]:
    """Tiles from files, folders (their LAS/LAZ files) and .vpc virtual point clouds, in a fixed order."""
    paths: List[str] = []
    for source in sources:
        if os.path.isdir(source):
            paths += sorted(p for p in glob.glob(os.path.join(source, "*")) if p.lower().endswith(TILE_SUFFIXES))
        elif source.lower().endswith(".vpc"):
            paths += vpc_tiles(source)
        elif os.path.isfile(source):
            if not source.lower().endswith(TILE_SUFFIXES):
                raise RoofReconError(f"Tile {source} is not a LAS/LAZ/COPC file")
            paths.append(source)
        else:
            raise RoofReconError(f"Tile source not found: {source}")
    paths = list(dict.fromkeys(os.path.abspath(p) for p in paths))
    if not paths:
        raise RoofReconError(f"No LAS/LAZ tile in {', '.join(sources) or 'the input'}")
    return [read_tile(p) for p in paths]


def tile_crs_wkt(tiles: Sequence[Tile], fallback_wkt: Optional[str] = None) -> Optional[str]:
    """The CRS of the first tile's header (tiles of one mosaic share it), else `fallback_wkt`."""
    return las_crs_wkt(tiles[0].path) or fallback_wkt


def vpc_tiles(path: str) -> List[str]:
    """The local files a virtual point cloud (.vpc, a STAC ItemCollection) lists."""
    try:
        with open(path, encoding="utf-8") as fh:
            doc = json.load(fh)
        hrefs = [f["assets"]["data"]["href"] for f in doc["features"]]
    except (OSError, ValueError, KeyError, TypeError) as exc:
        raise RoofReconError(f"{path} is not a virtual point cloud (.vpc) with data assets: {exc}") from exc
    base = os.path.dirname(os.path.abspath(path))
    out = [h if os.path.isabs(h) else os.path.normpath(os.path.join(base, h)) for h in hrefs]
    missing = [h for h in out if not os.path.isfile(h)]
    if missing:
        raise RoofReconError(f"{path} lists files that are not here (only local tiles are read): {missing[:3]}")
    return out


def owner_tile(xy: np.ndarray, bounds: np.ndarray) -> np.ndarray:
    """For each point (M, 2), the index of the tile (T, 4 bounds) that owns it: the first whose
    half-open extent holds it, else the nearest. Every tile applies the same rule, so a building
    seen by two tiles is kept by exactly one."""
    xy = np.asarray(xy, np.float64).reshape(-1, 2)
    x, y = xy[:, :1], xy[:, 1:]
    inside = (x >= bounds[:, 0]) & (x < bounds[:, 2]) & (y >= bounds[:, 1]) & (y < bounds[:, 3])
    dx = np.maximum(np.maximum(bounds[:, 0] - x, x - bounds[:, 2]), 0)
    dy = np.maximum(np.maximum(bounds[:, 1] - y, y - bounds[:, 3]), 0)
    return np.where(inside.any(axis=1), inside.argmax(axis=1), np.hypot(dx, dy).argmin(axis=1))


def buffered(bounds: Bounds, buffer_m: float) -> Bounds:
    return bounds[0] - buffer_m, bounds[1] - buffer_m, bounds[2] + buffer_m, bounds[3] + buffer_m


def overlaps(a: Bounds, b: Bounds) -> bool:
    return a[0] <= b[2] and b[0] <= a[2] and a[1] <= b[3] and b[1] <= a[3]


_READ: "OrderedDict[tuple, PointCloud]" = OrderedDict()   # see read_tile_points


def read_tile_points(tile: Tile, crs_wkt: Optional[str]) -> PointCloud:
    """Every point of a tile, decompressed once per process while it stays among the TILE_CACHE_MB
    most recently read (its arrays read-only: callers take subsets, which are copies)."""
    stat = os.stat(tile.path)   # a file rewritten since is read again
    key = (tile.path, stat.st_size, stat.st_mtime_ns, crs_wkt)
    cloud = _READ.pop(key, None)
    if cloud is None:
        cloud = read_point_cloud(tile.path, crs_wkt=crs_wkt)
        for a in _cloud_arrays(cloud):
            a.flags.writeable = False
    _READ[key] = cloud
    while len(_READ) > 1 and sum(a.nbytes for c in _READ.values() for a in _cloud_arrays(c)) > TILE_CACHE_MB * 2 ** 20:
        _READ.popitem(last=False)
    return cloud


def forget_tile_points() -> None:
    """Drop the tiles read_tile_points keeps (at the end of a run here; a worker keeps them for its
    next tiles until it ends)."""
    _READ.clear()


def _cloud_arrays(cloud: PointCloud) -> List[np.ndarray]:
    return [a for a in (cloud.xyz, cloud.rgb, cloud.classification, cloud.synthetic, *cloud.extra.values())
            if a is not None]


def points_in(tiles: Sequence[Tile], area: Bounds, crs_wkt: Optional[str]) -> PointCloud:
    """The points of the tiles that fall in `area`, a file at a time (memory stays at the tiles
    read_tile_points keeps plus what is kept), in a canonical order (by x, y, z) so that a
    building's points come in the same order whichever tiles they were read from."""
    parts = []
    for tile in tiles:
        if not overlaps(tile.bounds, area):
            continue
        cloud = read_tile_points(tile, crs_wkt)
        x, y = cloud.xyz[:, 0], cloud.xyz[:, 1]
        keep = (x >= area[0]) & (x <= area[2]) & (y >= area[1]) & (y <= area[3])
        parts.append(cloud.subset(np.flatnonzero(keep)))
    cloud = PointCloud.concatenate(parts)
    if parts:
        cloud.crs_wkt = parts[0].crs_wkt
    order = np.lexsort((cloud.xyz[:, 2], cloud.xyz[:, 1], cloud.xyz[:, 0]))
    return cloud.subset(order)


def ground_area(area: Bounds, tiles_m: Tuple[float, float] = GROUND_TILES_M) -> Bounds:
    """The extent of the anchored cloth tiles (with their margins) whose cores meet `area`."""
    core, margin = tiles_m
    pad = margin + GROUND_READ_EXTRA_M
    return (np.floor(area[0] / core) * core - pad, np.floor(area[1] / core) * core - pad,
            np.ceil(area[2] / core) * core + pad, np.ceil(area[3] / core) * core + pad)


def mask_window(path: Optional[str], area: Bounds) -> Optional[Raster]:
    """The cells of a mask raster (GeoTIFF, VRT) over `area`, on the raster's own grid."""
    if not path:
        return None
    import rasterio
    from rasterio.windows import from_bounds

    try:
        with rasterio.open(path) as src:
            window = from_bounds(*area, transform=src.transform).round_offsets().round_lengths()
            array = src.read(1, window=window, boundless=True, fill_value=0)
            return Raster(array, src.window_transform(window), src.crs.to_wkt() if src.crs else None, src.nodata)
    except rasterio.errors.RasterioIOError as exc:
        raise RoofReconError(f"Cannot read the building mask {path}: {exc}") from exc


@dataclass(frozen=True)
class MosaicConstants:
    """What a single cloud's pipeline estimates from the cloud itself, estimated once for a mosaic:
    per tile it would differ from tile to tile, and so would the buildings along the cuts."""
    mask_shift_m: Tuple[float, float] = (0.0, 0.0)
    roughness_split_m: Optional[float] = None


def mosaic_constants(tiles: Sequence[Tile], mask_path: Optional[str], crs_wkt: Optional[str],
                     align_m: float = 3.0, min_height_m: float = 2.0) -> MosaicConstants:
    """The mask's shift onto the points and the roof/foliage roughness split, measured as extraction
    measures them on one cloud, on the tiles nearest the mosaic's centre."""
    from .preparation.building_points import auto_roughness_limit_m, roughness_and_green
    from .preparation.mask_refinement import mask_offset_m

    bounds = np.array([t.bounds for t in tiles])
    centre = np.array([bounds[:, 0].min() + bounds[:, 2].max(), bounds[:, 1].min() + bounds[:, 3].max()]) / 2
    mid = np.column_stack([(bounds[:, 0] + bounds[:, 2]) / 2, (bounds[:, 1] + bounds[:, 3]) / 2])
    chosen = [tiles[k] for k in np.argsort(np.hypot(*(mid - centre).T), kind="stable")[:MOSAIC_SAMPLE_TILES]]
    cloud = points_in(chosen, (-np.inf, -np.inf, np.inf, np.inf), crs_wkt)
    # heights above the DTM of these tiles, as extraction measures them
    state = run_stages(PipelineState(cloud), PipelineConfig(ground_tiles_m=GROUND_TILES_M), STAGES[:1])
    high = cloud.xyz[:, 2] - state.dtm.sample(cloud.xyz[:, :2]) >= min_height_m
    split = auto_roughness_limit_m(roughness_and_green(cloud.subset(np.flatnonzero(high)))[0])
    shift = (0.0, 0.0)
    if mask_path and align_m > 0:
        lo, hi = cloud.xyz[:, :2].min(axis=0) - align_m, cloud.xyz[:, :2].max(axis=0) + align_m
        shift = mask_offset_m(mask_window(mask_path, (lo[0], lo[1], hi[0], hi[1])), cloud.xyz[:, :2], high, align_m)
    return MosaicConstants(tuple(float(v) for v in shift), float(split))


@dataclass(frozen=True)
class TileJob:
    index: int                   # of the tile in `tiles`
    tiles: Tuple[Tile, ...]
    results_folder: str
    mask_path: Optional[str] = None
    buffer_m: float = BUFFER_M
    crs_wkt: Optional[str] = None    # for tiles whose header has none
    config: PipelineConfig = PipelineConfig()
    mosaic: MosaicConstants = MosaicConstants()

    @property
    def tile(self) -> Tile:
        return self.tiles[self.index]

    @property
    def result_path(self) -> str:
        stem = os.path.splitext(self.tile.name)[0]
        return os.path.join(self.results_folder, f"{self.index:05d}_{stem}{RESULT_SUFFIX}")

    def expected_points(self) -> int:
        """Points in the tile and its buffer, from the headers (as if spread evenly over each tile):
        what its run costs, roughly."""
        lo = np.array(buffered(self.tile.bounds, self.buffer_m))
        bounds = np.array([t.bounds for t in self.tiles], np.float64)
        size = np.maximum(bounds[:, 2:] - bounds[:, :2], 1e-9)
        inside = np.clip(np.minimum(bounds[:, 2:], lo[2:]) - np.maximum(bounds[:, :2], lo[:2]), 0, None)
        return int(np.array([t.points for t in self.tiles]) @ (inside.prod(axis=1) / size.prod(axis=1)))

    def key(self) -> str:
        """What the tile's result was made from: the files it read (size, time), the mask, the buffer
        and the parameters. A result of another key is redone."""
        area = buffered(self.tile.bounds, self.buffer_m)
        read = [t for t in self.tiles if overlaps(t.bounds, area)] + ([Tile(self.mask_path, area)] if self.mask_path else [])
        files = [(t.path, os.path.getsize(t.path), os.path.getmtime(t.path)) for t in read]
        config = {k: (v if isinstance(v, (int, float, str, bool, type(None))) else repr(v))
                  for k, v in asdict(replace(self.config, footprints=None)).items()}
        text = json.dumps([files, self.buffer_m, self.crs_wkt, config, [t.bounds for t in self.tiles],
                           asdict(self.mosaic)], sort_keys=True)
        return hashlib.sha256(text.encode()).hexdigest()


def tile_state(job: TileJob, stages=STAGES) -> PipelineState:
    """The pipeline on the job's tile and its buffer: one process (the tiles are the parallel work);
    buildings seeded by where they are; the mask registered once for the mosaic; ground on cloth
    tiles anchored to a global grid, from every point of each cloth tile the buffer touches."""
    area = buffered(job.tile.bounds, job.buffer_m)
    config = replace(job.config, workers=1, location_seeds=True, mask_align_m=0.0, ground_tiles_m=GROUND_TILES_M,
                     roughness_split_m=job.mosaic.roughness_split_m)
    wide = ground_area(area)
    mask = mask_window(job.mask_path, wide)
    if mask is not None:
        mask = shifted(mask, *job.mosaic.mask_shift_m)
    state = PipelineState(points_in(job.tiles, wide, job.crs_wkt), mask)
    run_stages(state, config, stages[:1])
    x, y = state.cloud.xyz[:, 0], state.cloud.xyz[:, 1]
    keep = np.flatnonzero((x >= area[0]) & (x <= area[2]) & (y >= area[1]) & (y <= area[3]))
    state.cloud, state.ground = state.cloud.subset(keep), state.ground[keep]
    state.n_input = len(keep)
    return run_stages(state, config, stages[1:])


def reconstruct_tile(job: TileJob) -> Dict[str, object]:
    """One tile with its buffer through the pipeline; keeps the buildings it owns as JSON in the
    results folder. A summary dict: status "done", "kept" (finished by an earlier run) or "failed"
    with the reason; wall and CPU seconds (CPU: of the whole process, all its threads). Runs on a Dask worker: a module-level function of plain arguments."""
    t0, c0 = time.perf_counter(), time.process_time()
    summary = {"tile": job.tile.name, "index": job.index, "status": "done", "reason": "", "buildings": 0,
               "points": 0, "seconds": 0.0, "cpu_seconds": 0.0}
    key = job.key()
    kept = read_tile_models(job.result_path, key)
    if kept is not None:
        return dict(summary, status="kept", **kept[2])
    try:
        state = tile_state(job)
        summary["points"] = int(state.n_input)
        models, faces = owned_buildings(state, job)
        summary.update(buildings=len(models), seconds=round(time.perf_counter() - t0, 2),
                       cpu_seconds=round(time.process_time() - c0, 2))
        write_tile_models(job.result_path, key, models, faces, {k: summary[k] for k in ("buildings", "points",
                                                                                        "seconds", "cpu_seconds")})
    except Canceled:
        raise
    except (RoofReconError, MemoryError, ValueError) as exc:  # one bad tile must not stop the others
        summary.update(status="failed", reason=f"{type(exc).__name__}: {exc}",
                       seconds=round(time.perf_counter() - t0, 2), cpu_seconds=round(time.process_time() - c0, 2))
    return summary


def owned_buildings(state, job: TileJob):
    """(models, [(face, its primitive's params)]) of the buildings whose footprint centroid the job's
    tile owns."""
    from .primitives.records import primitive_record

    bounds = np.array([t.bounds for t in job.tiles], np.float64)
    modelled = [m for m in state.models if not m.footprint.is_empty]
    centroids = np.array([(m.footprint.centroid.x, m.footprint.centroid.y) for m in modelled]).reshape(-1, 2)
    mine = {m.building_id for m, owner in zip(modelled, owner_tile(centroids, bounds)) if owner == job.index}
    params = {p.primitive_id: primitive_record(p)["params"] for p in state.primitives}
    return ([m for m in state.models if m.building_id in mine],
            [(f, params[f.primitive_id]) for f in state.faces if f.building_id in mine])


def merged_results(jobs: Sequence[TileJob]):
    """(models, [(face, params)]) of every finished tile, building ids renumbered 0.. in tile order
    and primitive ids made unique over the result."""
    models, faces = [], []
    for job in jobs:
        found = read_tile_models(job.result_path, job.key())
        if found is None:
            continue
        tile_models, tile_faces, _ = found
        renumber = {m.building_id: len(models) + k for k, m in enumerate(tile_models)}
        primitive_offset = 1 + max((f.primitive_id for f, _ in faces), default=-1)
        for m in tile_models:
            m.building_id = renumber[m.building_id]
        for f, params in tile_faces:
            f.building_id = renumber[f.building_id]
            f.primitive_id += primitive_offset
        models += tile_models
        faces += tile_faces
    return models, faces


def reconstruct_tiles(jobs: Sequence[TileJob], client=None, progress: Progress = NO_PROGRESS) -> List[dict]:
    """Every job, on the Dask client's workers when one is given (else here, one after the other);
    summaries in job order. A worker that dies has its tile redone by another (Dask's retries).
    The workers take the largest tiles first: the last to finish are then small, and a worker does
    not wait long for the others at the end."""
    try:
        if client is None:
            out = []
            for k, job in enumerate(jobs):
                progress.update(k / max(len(jobs), 1))
                out.append(reconstruct_tile(job))
                progress.info(_line(out[-1]))
            progress.update(1.0)
            return out
        from .parallel import map_in_order

        forget_tile_points()    # the mosaic's, read here
        return map_in_order(client, reconstruct_tile, [(j,) for j in jobs], progress,
                            on_result=lambda k, s: progress.info(_line(s)),
                            priorities=[j.expected_points() for j in jobs])
    finally:
        forget_tile_points()


def _line(s: dict) -> str:
    return (f"tile {s['tile']}: {s['status']}, {s['buildings']} buildings, {s['seconds']:.1f} s"
            + (f" ({s['reason']})" if s["reason"] else ""))
