"""core/pipeline.py: the stages in order, in memory, deterministic, cancelable."""
from __future__ import annotations

import numpy as np
import pytest

from roofrecon.core.errors import Canceled
from roofrecon.core.pipeline import (STAGES, PipelineConfig, reconstruct_buildings, run_stages, stages_for,
                                     stages_from)
from roofrecon.core.point_cloud import CLUSTER_ID, PRIMITIVE_ID, ROOF_SHAPE
from roofrecon.core.progress import Progress


@pytest.fixture(scope="module")
def scene():
    from roofrecon.core.synthetic.scene import generate_scene

    return generate_scene(seed=11, size_m=70)


def test_every_stage_runs_in_order_and_each_building_gets_a_model(scene):
    log = []
    entered = []
    from contextlib import contextmanager

    @contextmanager
    def record(stage):
        entered.append(stage.key)
        yield

    xyz_before = scene.cloud.xyz.copy()
    state = reconstruct_buildings(scene.cloud, scene.building_mask, PipelineConfig(seed=0),
                                  Progress(log=log.append), stage_context=record)
    assert entered == [s.key for s in STAGES]
    assert [m for m in log if m.startswith("Step ")] == [f"Step {k + 1}/6: {s.name}" for k, s in enumerate(STAGES)]
    assert np.array_equal(scene.cloud.xyz, xyz_before) and CLUSTER_ID not in scene.cloud.extra
    ids = state.cloud.extra[CLUSTER_ID]
    assert {m.building_id for m in state.models} == set(np.unique(ids[ids >= 0]).tolist())
    assert all(m.status in ("ok", "fallback", "failed") and (m.status == "ok" or m.reason) for m in state.models)
    assert len(state.cloud) > state.n_input == len(scene.cloud)          # hole filling appended points
    assert state.cloud.synthetic[state.n_input:].all() and not state.cloud.synthetic[:state.n_input].any()
    assert {ROOF_SHAPE, PRIMITIVE_ID} <= set(state.cloud.extra)


def test_the_same_seed_gives_the_same_result_and_smoothing_can_be_left_out(scene):
    a = reconstruct_buildings(scene.cloud, scene.building_mask, PipelineConfig(seed=3))
    b = reconstruct_buildings(scene.cloud, scene.building_mask, PipelineConfig(seed=3))
    assert np.array_equal(a.cloud.extra[PRIMITIVE_ID], b.cloud.extra[PRIMITIVE_ID])
    assert [(m.building_id, m.status, m.lod) for m in a.models] == [(m.building_id, m.status, m.lod) for m in b.models]
    assert [s.key for s in stages_for(PipelineConfig(smooth=False))] == [s.key for s in STAGES if s.key != "smoothing"]
    raw = reconstruct_buildings(scene.cloud, scene.building_mask, PipelineConfig(seed=3, smooth=False))
    assert len(raw.cloud) == len(scene.cloud) and raw.models


def test_a_cancel_stops_the_run_between_stages(scene):
    started = []

    def log(message):
        started.append(message)

    progress = Progress(log=log, is_canceled=lambda: any(m.startswith("Step 2/") for m in started))
    with pytest.raises(Canceled):
        reconstruct_buildings(scene.cloud, scene.building_mask, PipelineConfig(), progress)
    assert not any(m.startswith("Step 3/") for m in started)


def test_later_stages_run_on_a_state_with_known_roof_shapes(scene):
    state = reconstruct_buildings(scene.cloud, scene.building_mask, PipelineConfig(seed=0))
    again = run_stages(state, PipelineConfig(seed=0), stages_from("primitives"))
    assert again.models and [s.key for s in stages_from("primitives")] == ["primitives", "models"]
    with pytest.raises(KeyError, match="no stage"):
        stages_from("roofs")


def test_buildings_spread_over_two_dask_workers_give_the_serial_result(monkeypatch):
    # A real LocalCluster of two processes; the per-building stages split the buildings into runs.
    import roofrecon.core.pipeline as pipeline
    from roofrecon.core.synthetic.scene import generate_scene

    pytest.importorskip("distributed")
    scene = generate_scene(seed=4, size_m=100)
    serial = reconstruct_buildings(scene.cloud, scene.building_mask, PipelineConfig(seed=2))
    monkeypatch.setattr(pipeline, "MIN_POINTS_TO_DISTRIBUTE", 1000)
    spread = reconstruct_buildings(scene.cloud, scene.building_mask, PipelineConfig(seed=2, workers=2))
    assert len(np.unique(serial.cloud.extra[CLUSTER_ID])) > 4      # several runs of buildings
    assert np.array_equal(serial.cloud.xyz, spread.cloud.xyz)          # smoothing and hole filling too
    assert np.array_equal(serial.cloud.extra[PRIMITIVE_ID], spread.cloud.extra[PRIMITIVE_ID])
    assert [(p.primitive_id, p.building_id, p.kind) for p in serial.primitives] == \
        [(p.primitive_id, p.building_id, p.kind) for p in spread.primitives]
    assert [(m.building_id, m.status, m.lod, round(m.footprint.area, 6)) for m in serial.models] == \
        [(m.building_id, m.status, m.lod, round(m.footprint.area, 6)) for m in spread.models]
    assert [(f.building_id, f.primitive_id, round(f.area_m2, 6)) for f in serial.faces] == \
        [(f.building_id, f.primitive_id, round(f.area_m2, 6)) for f in spread.faces]
    assert spread.client is None


def test_building_runs_cover_every_building_point_once():
    from roofrecon.core.pipeline import PipelineState, building_chunks, seen_from
    from roofrecon.core.point_cloud import PointCloud

    class FakeClient:        # building_chunks only asks the client how many workers it has
        def scheduler_info(self):
            return {"workers": {"a": 0, "b": 0}}

    rng = np.random.default_rng(0)
    ids = np.repeat(np.arange(40), rng.integers(1, 20000, 40)).astype(np.int32)
    ids = np.concatenate([ids, np.full(5000, -1, np.int32)])
    rng.shuffle(ids)
    state = PipelineState(PointCloud(np.zeros((len(ids), 3))), client=FakeClient())
    runs = building_chunks(ids, state)
    joined = np.sort(np.concatenate(runs))
    assert np.array_equal(joined, np.flatnonzero(ids >= 0))
    firsts = [ids[r].min() for r in runs]
    assert firsts == sorted(firsts) and all(ids[a].max() < ids[b].min() for a, b in zip(runs, runs[1:]))
    xyz = np.column_stack([rng.uniform(0, 500, (len(ids), 2)), np.zeros(len(ids))])
    seen = seen_from(xyz, ids, runs[0])
    assert (ids[seen] < 0).all()
    lo, hi = xyz[runs[0], :2].min(0), xyz[runs[0], :2].max(0)
    inside = np.flatnonzero((ids < 0) & (xyz[:, :2] >= lo).all(1) & (xyz[:, :2] <= hi).all(1))
    assert set(inside.tolist()) <= set(seen.tolist())
