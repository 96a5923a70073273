"""Property test of the whole pipeline on random small scenes (issue 23 item 9; `pytest -k fuzz`):
every building gets a model or a reason, every solid is closed under the strict check and valid,
and the same seed gives the same models."""
from __future__ import annotations

import numpy as np
import pytest

from roofrecon.core.models.building_model import model_triangles
from roofrecon.core.models.building_solid import solid_problems
from roofrecon.core.models.shell_check import shell_check
from roofrecon.core.pipeline import PipelineConfig, reconstruct_buildings
from roofrecon.core.point_cloud import CLUSTER_ID
from roofrecon.core.synthetic.layout import SCENE_KINDS
from roofrecon.core.synthetic.noise_models import HELD_OUT_PRESETS, PRESETS
from roofrecon.core.synthetic.scene import generate_scene

SEEDS = tuple(range(12))           # 4: two fallbacks (no roof primitives); 10: no building found
SCENE_SIZE_M = (40.0, 60.0)       # tiny: a few seconds a run
DENSITY_PER_M2 = (2.0, 8.0)
NOISE_PRESETS = sorted(set(PRESETS) - set(HELD_OUT_PRESETS))   # (the held-out ones judge the benchmarks alone)


def _random_run(seed: int):
    """A scene drawn from the seed (size, kind, noise model, density, buildings, with or without a
    mask) and the pipeline's run on it with that seed."""
    rng = np.random.default_rng(1000 + seed)
    scene = generate_scene(seed=seed, size_m=rng.uniform(*SCENE_SIZE_M), kind=str(rng.choice(sorted(SCENE_KINDS))),
                           noise_model=str(rng.choice(NOISE_PRESETS)), density_per_m2=rng.uniform(*DENSITY_PER_M2),
                           n_buildings=int(rng.integers(1, 4)))
    mask = scene.building_mask if rng.random() < 0.75 else None
    return reconstruct_buildings(scene.cloud, mask, PipelineConfig(seed=seed))


@pytest.fixture(scope="module")
def runs():
    return {}


def _run(runs, seed):
    if seed not in runs:
        runs[seed] = _random_run(seed)
    return runs[seed]


def _signature(models):
    """Everything a model says, its solids' coordinates included, as comparable plain values."""
    return [(m.building_id, m.status, m.reason, m.lod, m.footprint.wkb,
             {lod: [(s.semantic, s.ring.tobytes(), [h.tobytes() for h in s.holes]) for s in surfaces]
              for lod, surfaces in m.surfaces.items()}) for m in models]


@pytest.mark.parametrize("seed", SEEDS)
def test_fuzz_property_every_building_gets_a_model_or_a_reason(runs, seed):
    state = _run(runs, seed)
    clusters = set(np.unique(state.cloud.dimension(CLUSTER_ID)).tolist()) - {-1}
    ids = [m.building_id for m in state.models]
    assert len(ids) == len(set(ids)) and clusters <= set(ids)
    for m in state.models:
        assert m.status in ("ok", "fallback", "failed"), m.status
        assert (m.status == "ok") == (m.lod == "2.2") and (m.status == "failed") == (m.lod == "")
        assert m.status == "ok" or m.reason.strip(), (m.building_id, m.status)
        assert m.status == "failed" or m.surfaces[m.lod], m.building_id


@pytest.mark.parametrize("seed", SEEDS)
def test_fuzz_property_every_solid_is_closed_and_valid(runs, seed):
    """Closed as surfaces (GeoPackage, CityJSON) and as the OBJ's triangles; valid: outward, planar
    faces that do not self-intersect."""
    bad = []
    for m in _run(runs, seed).models:
        for lod, surfaces in m.surfaces.items():
            problems = shell_check(surfaces).problems() + shell_check(model_triangles(m, lod)).problems()
            if problems or solid_problems(surfaces):
                bad.append((m.building_id, lod, problems, solid_problems(surfaces)))
    assert bad == []


@pytest.mark.parametrize("seed", SEEDS)
def test_fuzz_property_the_same_seed_gives_the_same_models(runs, seed):
    assert _signature(_random_run(seed).models) == _signature(_run(runs, seed).models)
