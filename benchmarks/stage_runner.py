"""The whole core pipeline on one scene, stage by stage, with time and peak memory per stage.

Stages are imported defensively: a stage whose module or function is not there yet is reported
as "missing" (and what needs it as "skipped"), never a crash, so the benchmark runs at every commit.
"""
from __future__ import annotations

import importlib
import os
import threading
import time
import traceback
from dataclasses import dataclass, field
from typing import Callable, Dict, List, Optional

import numpy as np

PAGE = os.sysconf("SC_PAGE_SIZE") if hasattr(os, "sysconf") else 4096


def rss_bytes() -> int:
    """Resident set size of this process (Linux /proc; 0 elsewhere)."""
    try:
        with open("/proc/self/statm") as f:
            return int(f.read().split()[1]) * PAGE
    except (OSError, ValueError, IndexError):
        return 0


class PeakMemory:
    """Samples the RSS in a thread: catches numpy, torch and open3d allocations alike."""

    def __init__(self, interval_s: float = 0.01):
        self.interval_s = interval_s
        self.start = self.peak = 0
        self._stop = threading.Event()

    def __enter__(self):
        self.start = self.peak = rss_bytes()
        self._thread = threading.Thread(target=self._sample, daemon=True)
        self._thread.start()
        return self

    def _sample(self):
        while not self._stop.wait(self.interval_s):
            self.peak = max(self.peak, rss_bytes())

    def __exit__(self, *exc):
        self._stop.set()
        self._thread.join()
        self.peak = max(self.peak, rss_bytes())


@dataclass
class StageRecord:
    name: str
    status: str = "ok"          # ok, missing, skipped, failed
    seconds: float = 0.0
    peak_mb: float = 0.0        # peak RSS during the stage
    extra_mb: float = 0.0       # peak RSS above the RSS at the stage's start
    note: str = ""


@dataclass
class StageLog:
    records: List[StageRecord] = field(default_factory=list)

    def run(self, name: str, fn: Optional[Callable], *args, needs_ok: bool = True, **kwargs):
        """fn(*args, **kwargs) timed; None when missing, skipped or failed (recorded either way)."""
        record = StageRecord(name)
        self.records.append(record)
        if fn is None:
            record.status, record.note = "missing", "stage not in core/ yet"
            return None
        if not needs_ok:
            record.status, record.note = "skipped", "an earlier stage is missing or failed"
            return None
        t0 = time.perf_counter()
        try:
            with PeakMemory() as mem:
                result = fn(*args, **kwargs)
        except Exception as exc:  # a benchmark reports a broken stage, it does not stop
            record.status = "failed"
            record.note = f"{type(exc).__name__}: {exc}"[:300]
            record.seconds = time.perf_counter() - t0
            traceback.print_exc()
            return None
        record.seconds = time.perf_counter() - t0
        record.peak_mb = mem.peak / 1e6
        record.extra_mb = (mem.peak - mem.start) / 1e6
        return result

    def note(self, text: str):
        if self.records:
            self.records[-1].note = (self.records[-1].note + "; " if self.records[-1].note else "") + text


def core_function(module: str, name: str) -> Optional[Callable]:
    """roofrecon.core.<module>.<name>, or None when it does not exist (yet)."""
    try:
        return getattr(importlib.import_module(f"roofrecon.core.{module}"), name)
    except (ImportError, AttributeError):
        return None
    except Exception:  # a module that is half-written must not stop the benchmark
        traceback.print_exc()
        return None


def nearest_colour(xyz_new: np.ndarray, xyz: np.ndarray, rgb: Optional[np.ndarray]) -> Optional[np.ndarray]:
    """Colour of each new (hole-filling) point from the nearest original point."""
    if rgb is None:
        return None
    if len(xyz_new) == 0:
        return np.zeros((0, 3), np.float32)
    from scipy.spatial import cKDTree

    _, idx = cKDTree(xyz[:, :2]).query(xyz_new[:, :2])
    return rgb[idx]


@dataclass
class PipelineResult:
    log: StageLog
    triangles: Dict[int, np.ndarray] = field(default_factory=dict)
    roof_shape: Optional[np.ndarray] = None      # per building point (original points only)
    shapes_by_model: Dict[str, np.ndarray] = field(default_factory=dict)   # the same, per classifier
    truth_shape: Optional[np.ndarray] = None     # the same points' true shape, where known
    cluster_id: Optional[np.ndarray] = None
    n_buildings_modelled: int = 0
    shape_source: str = ""


def prepare_points(log: StageLog, cloud, mask, cell_size_m: float, seed: int):
    """Stages 1-3: DTM, building points and clusters, smoothing and hole filling."""
    ground_filter = core_function("preparation.ground_filter", "ground_filter")
    dtm_from_ground = core_function("preparation.ground_filter", "dtm_from_ground")
    xyz = cloud.xyz
    ground = log.run("1 ground filter (CSF)", ground_filter, xyz)
    if ground is not None and mask is not None:
        ground = core_function("preparation.ground_filter", "ground_outside_buildings")(xyz, ground, mask)
    dtm = None
    if ground is not None:
        xy = xyz[:, :2]
        bounds = (*xy.min(axis=0), *xy.max(axis=0))
        dtm = log.run("1 DTM from ground", dtm_from_ground, xyz[ground], bounds, cell_size_m, cloud.crs_wkt)
    else:
        log.run("1 DTM from ground", dtm_from_ground, needs_ok=False)
    extract = core_function("preparation.extraction", "extract_building_points")
    found = log.run("3 building points + clusters", extract, cloud, dtm, mask, needs_ok=dtm is not None)
    if found is None:
        return dtm, None, None, None
    index = np.flatnonzero(found.cluster_id >= 0)
    cid = found.cluster_id[index]
    bxyz = xyz[index]
    mls = core_function("preparation.smoothing", "moving_least_squares")
    median = core_function("preparation.smoothing", "median_filter_heights")
    fill = core_function("preparation.smoothing", "fill_holes")
    smoothed = log.run("2 moving least squares", mls, bxyz, cluster_id=cid)
    bxyz = smoothed if smoothed is not None else bxyz
    filtered = log.run("2 median filter", median, bxyz, cluster_id=cid)
    bxyz = filtered if filtered is not None else bxyz
    filled = log.run("2 hole filling", fill, bxyz, cluster_id=cid, return_cluster_id=True)
    new_xyz, new_cid = filled if filled is not None else (np.zeros((0, 3)), np.zeros(0, np.int32))
    return dtm, index, np.concatenate([bxyz, new_xyz]), np.concatenate([cid, new_cid])


def run_pipeline(cloud, mask, seed: int, roof_models: Optional[dict] = None,
                 cell_size_m: float = 0.5) -> PipelineResult:
    """All stages; returns the models' triangles by building and the per-point roof shapes.

    roof_models: {training name: model}; the first drives the later stages, the others are
    only run for their accuracy. None or empty: the shipped default model.
    """
    log = StageLog()
    out = PipelineResult(log)
    dtm, index, pxyz, pcid = prepare_points(log, cloud, mask, cell_size_m, seed)
    if index is None:
        for name in ("4 roof shapes", "6 primitives", "8 building models"):
            log.run(name, lambda: None, needs_ok=False)
        return out
    n_orig = len(index)
    rgb = None if cloud.rgb is None else cloud.rgb[index]
    prgb = None if rgb is None else np.concatenate([rgb, nearest_colour(pxyz[n_orig:], pxyz[:n_orig], rgb)])
    out.cluster_id = pcid[:n_orig]
    if "truth_roof_shape" in cloud.extra:
        out.truth_shape = cloud.extra["truth_roof_shape"][index]

    segment = core_function("roof_shape.inference", "segment_roof_shapes")
    roof_models = dict(roof_models or {"synthesized": None})
    shapes = None
    for k, (training, model) in enumerate(roof_models.items()):
        kwargs = {} if model is None else {"model": model}
        found = log.run(f"4 roof shapes ({training})", segment, pxyz, pcid, prgb, seed=seed, **kwargs)
        if found is not None:
            out.shapes_by_model[training] = found[0][:n_orig]
        if k == 0:
            shapes = found
    if shapes is None:
        # Keep the geometric stages measurable: every point treated as planar (flat/sloped).
        roof_shape = np.ones(len(pxyz), np.uint8)
        out.shape_source = "no classifier: all points treated as planar"
        log.note("downstream stages use shape 'sloped' for every point")
    else:
        roof_shape = shapes[0]
        out.shape_source = "classifier"
        out.roof_shape = roof_shape[:n_orig]

    fit = core_function("primitives.fitting", "fit_roof_primitives")
    adapt = core_function("primitives.noise_level", "parameters_for_cloud")
    kwargs = {}
    if adapt is not None and fit is not None:  # as "Fit roof primitives" does by default
        kwargs["params"], noise = adapt(core_function("primitives.parameters", "RansacParameters")(), pxyz, pcid,
                                        roof_shape, seed)
        log.note(f"roof noise {noise:.3f} m: inlier threshold {kwargs['params'].distance_threshold_m:.2f} m")
    fitted = log.run("6 primitives (hierarchical RANSAC)", fit, pxyz, pcid, roof_shape, prgb, seed=seed, **kwargs)
    build = core_function("models.building_model", "build_building_models")
    triangles_of = core_function("models.building_model", "model_triangles")
    if fitted is None or dtm is None:
        log.run("7-8 boundaries, topology, models", build, needs_ok=False)
        return out
    primitive_id, primitives = fitted
    # the other points too, as "Reconstruct buildings" passes them: the ground they show tells a
    # courtyard from a matching void
    others = np.ones(len(cloud), bool)
    others[index] = False
    none = np.full(int(others.sum()), -1)
    built = log.run("7-8 boundaries, topology, models", build, np.concatenate([pxyz, cloud.xyz[others]]),
                    np.concatenate([pcid, none]), np.concatenate([primitive_id, none]), primitives, dtm)
    if built is not None and triangles_of is not None:
        out.triangles = model_triangle_sets(built, triangles_of)
        out.n_buildings_modelled = len(out.triangles)
        failed = sum(1 for m in built[1] if m.status != "ok")
        log.note(f"{len(built[1])} models, {failed} fallback/failed, {out.n_buildings_modelled} with triangles")
    return out


def model_triangle_sets(built, triangles_of) -> Dict[int, np.ndarray]:
    """{building id + 1: (T, 3, 3)} of the best LoD each model has (cluster ids start at 0;
    rasterized id rasters keep 0 for "no building")."""
    _, models = built
    sets = {}
    for model in models:
        if not model.lod:
            continue
        try:
            tris = np.asarray(triangles_of(model, model.lod), np.float64).reshape(-1, 3, 3)
        except Exception as exc:  # one model that cannot be triangulated must not hide the others
            print(f"building {model.building_id}: no triangles ({type(exc).__name__}: {exc})")
            continue
        if len(tris):
            sets[int(model.building_id) + 1] = tris
    return sets
