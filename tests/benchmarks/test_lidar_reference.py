"""The benchmark's roof shape truth on lidar: a step between two flat roof levels is no slope."""
from __future__ import annotations

import numpy as np

from roofrecon.core.point_cloud import CLASS_BUILDING, PointCloud

def _lidar_roofs(rng):
    """Two flat roof levels 3 m apart (with their wall) next to a 30-degree gable, 10 points per m2."""
    xy = rng.uniform((0, 0), (40, 20), (8000, 2))
    z = np.where(xy[:, 0] < 20, 10.0, 13.0)
    wall = np.column_stack([np.full(150, 20.0), rng.uniform(0, 20, 150), rng.uniform(10, 13, 150)])
    flat = np.concatenate([np.column_stack([xy, z]), wall])
    g = rng.uniform((60, 0), (72, 20), (2400, 2))
    gable = np.column_stack([g, 8.0 + np.tan(np.radians(30)) * (6.0 - np.abs(g[:, 0] - 66.0))])
    xyz = np.concatenate([flat, gable])
    xyz[:, 2] += rng.normal(0, 0.02, len(xyz))
    return xyz, np.r_[np.zeros(len(flat), bool), np.ones(len(gable), bool)], len(xy)


def test_step_between_flat_roofs_is_flat_and_gable_is_sloped(bench_module):
    lidar_reference = bench_module("lidar_reference")
    xyz, is_gable, n_flat_roof = _lidar_roofs(np.random.default_rng(0))
    cloud = PointCloud(xyz, classification=np.full(len(xyz), CLASS_BUILDING, np.uint8))
    truth = lidar_reference.lidar_roof_shapes(cloud)
    flat_roof = np.arange(len(xyz)) < n_flat_roof
    near_step = flat_roof & (np.abs(xyz[:, 0] - 20.0) < 1.5)
    assert np.mean(truth[near_step] == 0) > 0.95       # a least-squares plane across the step is steep
    assert np.mean(truth[flat_roof] == 0) > 0.99
    assert np.mean(truth[is_gable] == 1) > 0.95
    assert np.mean(truth[~flat_roof & ~is_gable] == 255) > 0.5  # the wall, but where it meets a roof
