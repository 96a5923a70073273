"""The benchmark's footprint of the input points, the ceiling for footprints scored against real outlines."""
from __future__ import annotations

import numpy as np
import pytest


@pytest.fixture(scope="module")
def bench_models(bench_module):
    return bench_module("bench_models")


def test_points_footprint_covers_the_roofs_bridges_their_voids_and_keeps_them_apart(bench_models):
    rng = np.random.default_rng(4)
    a = rng.uniform((0, 0), (12, 10), (600, 2))
    a = a[np.hypot(a[:, 0] - 6, a[:, 1] - 5) > 0.6]          # a 1.2 m void (shadow) in the first roof
    b = rng.uniform((30, 0), (38, 6), (240, 2))
    fp = bench_models.points_footprint(np.concatenate([a, b]) + [200_000.0, 5_000_000.0])
    assert len(getattr(fp, "geoms", [fp])) == 2               # two roofs 18 m apart stay two
    assert 0.9 * (120 + 48) < fp.area < 1.15 * (120 + 48)
    assert all(len(g.interiors) == 0 for g in fp.geoms)


def test_points_under_a_higher_roof_of_their_building_are_told_apart(bench_models):
    # a lower roof at 3 m running 0.5 m under the eave of an upper one at 6 m, and a neighbour's
    # higher roof beside it (another building: its height hides nothing)
    x, y = np.meshgrid(np.arange(0.0, 10.0, 0.2), np.arange(0.0, 4.0, 0.2))
    lower = np.column_stack([x.ravel(), y.ravel(), np.full(x.size, 3.0)])
    upper = lower[lower[:, 0] >= 5.5] + [0.05, 0.05, 3.0]
    neighbour = lower[lower[:, 0] < 2.0] + [-2.1, 0.0, 5.0]
    xyz = np.concatenate([lower, upper, neighbour])
    cid = np.repeat([0, 0, 1], [len(lower), len(upper), len(neighbour)])
    pid = np.repeat([0, 1, 2], [len(lower), len(upper), len(neighbour)])
    pid[0] = -1                                                # unlabelled points are never counted
    hidden = bench_models.under_higher_points(xyz, cid, pid)
    low = xyz[:, 2] == 3.0
    assert hidden[low & (xyz[:, 0] >= 5.5)].all()              # under the eave
    assert not hidden[low & (xyz[:, 0] < 5.2)].any()           # farther than 0.3 m from it, or by the neighbour
    assert not hidden[~low].any()


def test_st_barth_lidar_faces_fit_the_roof_seen_from_above(bench_models, shared_data):
    # hip roofs whose ridge lines end in steps at their feet, and roofs stepping into each other
    from roofrecon.core.io.point_cloud_io import read_point_cloud
    from roofrecon.core.point_cloud import PRIMITIVE_ID

    laz = bench_models.LIDAR[1][1]
    cloud = read_point_cloud(str(shared_data / laz), require_crs=False)
    dtm, cid = bench_models._lidar_inputs(cloud)
    state, _ = bench_models.primitives_and_models(cloud.xyz, cloud.rgb, cid, np.ones(len(cloud), np.uint8), dtm, 101)
    faces, models, prims, pid = state.faces, state.models, state.primitives, state.cloud.extra[PRIMITIVE_ID]
    assert all(m.status == "ok" for m in models)
    assert min(f.polygon.area for f in faces) >= 1.0             # no sliver split off by a repair
    fit = bench_models.top_surface_fit(faces, prims, cloud.xyz, cid, pid)
    # 0.92-0.99 over seeds 101-118 (and platforms: the fit is chaotic in the last bits); 0.88 with
    # ridges cut across
    assert fit["face_within_primitive_rmse_share_top_surface"] >= 0.90
    assert fit["median_model_rmse_top_surface_m"] < 0.06
