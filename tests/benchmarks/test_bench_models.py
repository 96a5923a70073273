"""The benchmark's footprint of the input points, the ceiling for footprints scored against real outlines."""
from __future__ import annotations

import importlib.util
import sys
from pathlib import Path

import numpy as np

_SPEC = importlib.util.spec_from_file_location(
    "bench_models", Path(__file__).resolve().parents[2] / "benchmarks" / "bench_models.py")
bench_models = importlib.util.module_from_spec(_SPEC)
sys.modules[_SPEC.name] = bench_models
_SPEC.loader.exec_module(bench_models)


def test_points_footprint_covers_the_roofs_bridges_their_voids_and_keeps_them_apart():
    rng = np.random.default_rng(4)
    a = rng.uniform((0, 0), (12, 10), (600, 2))
    a = a[np.hypot(a[:, 0] - 6, a[:, 1] - 5) > 0.6]          # a 1.2 m void (shadow) in the first roof
    b = rng.uniform((30, 0), (38, 6), (240, 2))
    fp = bench_models.points_footprint(np.concatenate([a, b]) + [200_000.0, 5_000_000.0])
    assert len(getattr(fp, "geoms", [fp])) == 2               # two roofs 18 m apart stay two
    assert 0.9 * (120 + 48) < fp.area < 1.15 * (120 + 48)
    assert all(len(g.interiors) == 0 for g in fp.geoms)
