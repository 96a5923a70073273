"""The robustness benchmark: --quick runs kinds x noise models, names the held-out models, and every
figure that is a share lies in [0, 1]."""
from __future__ import annotations

import importlib.util
import json
import math
import sys
from pathlib import Path

import numpy as np

_BENCH = Path(__file__).resolve().parents[2] / "benchmarks"


def _load(name):
    if str(_BENCH) not in sys.path:
        sys.path.insert(0, str(_BENCH))  # bench_robustness imports stage_runner as its neighbour
    if name not in sys.modules:
        spec = importlib.util.spec_from_file_location(name, _BENCH / f"{name}.py")
        module = importlib.util.module_from_spec(spec)
        sys.modules[name] = module
        spec.loader.exec_module(module)
    return sys.modules[name]


def test_quick_benchmark_table_names_held_out_models_and_shares_are_fractions(tmp_path):
    bench = _load("bench_robustness")
    assert bench.main(["--quick", "--size", "60", "--buildings", "3", "--out", str(tmp_path)]) == 0
    report = json.loads((tmp_path / "bench_robustness.json").read_text())
    cells = report["cells"]
    assert [(c["kind"], c["noise_model"]) for c in cells] == [
        (k, n) for k in bench.QUICK_KINDS for n in bench.QUICK_NOISE_MODELS]
    assert set(report["held_out_noise_models"]) == set(bench.HELD_OUT_PRESETS)
    assert any(c["held_out"] for c in cells) and not all(c["held_out"] for c in cells)
    for c in cells:
        for key in bench.FRACTIONS:
            v = c.get(key)
            assert v is None or 0.0 <= v <= 1.0, (c["scene"], key, v)
        assert c["z68_m"] is None or c["z68_m"] >= 0.0
        assert c["pitched_as_curved"] <= c["pitched"] and c["curved_as_planar"] <= c["curved"]
    assert math.isfinite(cells[0]["iou_3d_lod1_floor"]) and cells[0]["shape_accuracy"] is not None
    # the worst cell is a cell, and no better than the mean
    for key, worst in report["worst"].items():
        assert worst["cell"] in {c["scene"] for c in cells}
        assert (worst["value"] >= report["mean"][key]) if key == "z68_m" else (worst["value"] <= report["mean"][key])
    text = (tmp_path / "bench_robustness.md").read_text()
    table = [line for line in text.splitlines() if line.startswith("| ") and " | HELD OUT |" in line]
    assert len(table) == sum(c["held_out"] for c in cells)


def test_lod1_floor_is_a_flat_block_at_the_median_height_of_each_mask_component():
    from roofrecon.core.raster import Raster, grid_for_bounds

    bench = _load("bench_robustness")
    transform, shape = grid_for_bounds(0.0, 0.0, 10.0, 10.0, 0.5)
    mask = np.zeros(shape, np.uint8)
    mask[2:6, 2:6] = 1      # a building in the north-west
    mask[12:18, 10:18] = 1  # another in the south-east
    m = Raster(mask, transform)
    xyz = np.array([[1.5, 8.5, 10.0], [2.5, 7.5, 12.0], [2.0, 8.0, 30.0],   # on the first: median 12
                    [6.0, 2.0, 4.0], [7.5, 2.5, 5.0], [0.1, 0.1, 99.0]])    # second: median 4 (lower of two)
    dsm, floor = bench.lod1_floor(xyz, m, np.zeros(shape))
    np.testing.assert_array_equal(floor, mask > 0)
    assert np.all(dsm[2:6, 2:6] == 12.0) and np.all(dsm[12:18, 10:18] == 4.0) and dsm[0, 0] == 0.0


def test_a_cell_whose_pipeline_fails_is_reported_not_fatal(tmp_path):
    """Facades seen (oblique_walls) on this downtown scene broke a stage (the median filter gave
    facade points NaN heights) and, with it, the whole benchmark run: the cell says so, the run goes on."""
    bench = _load("bench_robustness")
    report = bench.run(["downtown"], ["oblique_walls", "sharp"], 60.0, 20, out_dir=str(tmp_path), n_buildings=3)
    walls, sharp = report["cells"]
    assert walls["held_out"] and ("failed" in walls or walls["shape_accuracy"] is not None)
    assert "failed" not in sharp and sharp["shape_accuracy"] is not None
    assert "Cells where the pipeline failed" in (tmp_path / "bench_robustness.md").read_text()
