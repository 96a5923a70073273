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
