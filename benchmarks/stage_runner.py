"""The pipeline of core/pipeline.py on one scene, with time and peak memory per stage."""
from __future__ import annotations

import os
import threading
import time
from contextlib import contextmanager
from dataclasses import dataclass, field
from typing import Dict, List, Optional

import numpy as np

from roofrecon.core.models.building_model import model_triangles
from roofrecon.core.pipeline import PipelineConfig, PipelineState, reconstruct_buildings
from roofrecon.core.point_cloud import CLUSTER_ID, ROOF_SHAPE
from roofrecon.core.roof_shape import segment_roof_shapes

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

    @contextmanager
    def stage(self, name: str):
        """Times the block and samples its peak memory; a failure is recorded, then raised."""
        record = StageRecord(name)
        self.records.append(record)
        t0 = time.perf_counter()
        try:
            with PeakMemory() as mem:
                yield record
        except Exception as exc:
            record.status, record.note = "failed", f"{type(exc).__name__}: {exc}"[:300]
            raise
        finally:
            record.seconds = time.perf_counter() - t0
            record.peak_mb = mem.peak / 1e6
            record.extra_mb = (mem.peak - mem.start) / 1e6

    def note(self, text: str):
        if self.records:
            self.records[-1].note = (self.records[-1].note + "; " if self.records[-1].note else "") + text


@dataclass
class PipelineResult:
    log: StageLog
    state: Optional[PipelineState] = None
    triangles: Dict[int, np.ndarray] = field(default_factory=dict)
    roof_shape: Optional[np.ndarray] = None      # per building point (original points only)
    shapes_by_model: Dict[str, np.ndarray] = field(default_factory=dict)   # the network alone, per classifier
    network_roof_shape: Optional[np.ndarray] = None  # the same before primitive fitting had its say
    truth_shape: Optional[np.ndarray] = None     # the same points' true shape, where known
    cluster_id: Optional[np.ndarray] = None
    n_buildings_modelled: int = 0
    shape_source: str = "classifier"


def run_pipeline(cloud, mask, seed: int, roof_models: Optional[dict] = None) -> PipelineResult:
    """reconstruct_buildings with its defaults; the models' triangles by building id and the per-point
    roof shapes. roof_models: {training name: model}; the first drives the later stages, the others
    are only run on the same points for their accuracy. None or empty: the shipped model."""
    log = StageLog()
    out = PipelineResult(log)
    roof_models = dict(roof_models or {"synthesized": None})
    first = next(iter(roof_models.values()))
    config = PipelineConfig(seed=seed, roof_shape_model=first)
    state = reconstruct_buildings(cloud, mask, config, stage_context=lambda s: log.stage(s.name))
    out.state = state
    shaped = state.cloud
    ids = shaped.extra[CLUSTER_ID]
    index = np.flatnonzero(ids[:state.n_input] >= 0)       # the input's building points
    out.cluster_id = ids[index]
    out.roof_shape = shaped.extra[ROOF_SHAPE][index]
    if state.network_roof_shape is not None:
        out.network_roof_shape = state.network_roof_shape[index]
    if "truth_roof_shape" in cloud.extra:
        out.truth_shape = cloud.extra["truth_roof_shape"][index]
    for k, (training, model) in enumerate(roof_models.items()):
        if k == 0:  # the network's labels, as the paper's table compares networks
            out.shapes_by_model[training] = out.roof_shape if out.network_roof_shape is None else out.network_roof_shape
            continue
        with log.stage(f"roof shapes ({training}), for its accuracy"):
            found, _ = segment_roof_shapes(shaped.xyz, ids, shaped.rgb, model=model, seed=seed)
        out.shapes_by_model[training] = found[index]
    out.triangles = model_triangle_sets(state.models)
    out.n_buildings_modelled = len(out.triangles)
    failed = sum(1 for m in state.models if m.status != "ok")
    log.note(f"{len(state.models)} models, {failed} fallback/failed, {out.n_buildings_modelled} with triangles")
    return out


def model_triangle_sets(models) -> Dict[int, np.ndarray]:
    """{building id: (T, 3, 3)} of the best LoD each model has."""
    sets = {}
    for model in models:
        if not model.lod:
            continue
        tris = np.asarray(model_triangles(model, model.lod), np.float64).reshape(-1, 3, 3)
        if len(tris):
            sets[int(model.building_id)] = tris
    return sets
