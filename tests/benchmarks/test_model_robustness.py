"""The robustness benchmark counts every building of every run once, and names why a model fell back."""
from __future__ import annotations

import pytest


@pytest.fixture(scope="module")
def robustness(bench_module):
    return bench_module("bench_model_robustness")


def test_reasons_are_tallied_without_their_numbers(robustness):
    from roofrecon.core.models.building_model import BuildingModel

    models = [BuildingModel(0, "ok", "", "2.2"), BuildingModel(1, "fallback", "LoD2.2 failed: 3 faces", "1.3"),
              BuildingModel(2, "fallback", "LoD2.2 failed: 12 faces", "1.3"), BuildingModel(3, "failed", "", "")]
    c = robustness.tally(models)
    assert (c["ok"], c["fallback"], c["failed"]) == (1, 2, 1)
    assert c["reason: LoD2.2 failed: # faces"] == 2 and c["reason: (none)"] == 1
    assert robustness._ranges("101-103,7") == [101, 102, 103, 7]
    assert robustness._ranges("0,0.002", float) == [0.0, 0.002]


def test_every_building_of_a_small_scene_is_counted_once_per_run(robustness):
    from roofrecon.core.synthetic.scene import generate_scene

    runs = robustness.synthetic_runs([3], 60.0, 101)
    buildings = len(generate_scene(seed=3, size_m=60.0, density_per_m2=6.0, noise_rms_m=0.4).buildings)
    assert buildings >= 2
    for c in runs.values():
        assert c["runs"] == 1
        assert c["ok"] + c["fallback"] + c["failed"] == buildings
        assert c["ok"] >= buildings - 1
