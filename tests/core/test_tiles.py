"""core/tiles.py: many tiles as one result, whatever the cuts; on a real Dask LocalCluster; resumable."""
from __future__ import annotations

import os

import numpy as np
import pytest

from roofrecon.core.evaluation.rasterize import rasterize_models
from roofrecon.core.models.building_model import model_triangles
from roofrecon.core.tiles import (TileJob, find_tiles, merged_results, mosaic_constants, owner_tile,
                                  reconstruct_tiles)

BUFFER_M = 20.0


def _jobs(tiles, tiled_scene, results):
    os.makedirs(results, exist_ok=True)
    tiles = tuple(tiles)
    mosaic = mosaic_constants(tiles, tiled_scene["mask"], None)
    return [TileJob(k, tiles, str(results), tiled_scene["mask"], BUFFER_M, mosaic=mosaic) for k in range(len(tiles))]


def _volumes(models, dtm):
    tris = {m.building_id: model_triangles(m) for m in models if m.lod}
    return rasterize_models(tris, dtm.transform, dtm.shape, fill=dtm.array.astype(np.float64))


def per_building_iou_3d(reference, test, dtm):
    """{reference building: 3D IoU with the test building covering most of it} above the DTM."""
    (d_ref, m_ref, i_ref), (d_test, m_test, i_test) = _volumes(reference, dtm), _volumes(test, dtm)
    ground = dtm.array.astype(np.float64)
    out = {}
    for b in np.unique(i_ref[m_ref]):
        cells = i_ref == b
        other = np.bincount(i_test[cells & m_test]).argmax() if (cells & m_test).any() else -2
        union = cells | (i_test == other)
        h_ref = np.where(cells, d_ref - ground, 0.0)[union]
        h_test = np.where(i_test == other, d_test - ground, 0.0)[union]
        out[int(b)] = float(np.minimum(h_ref, h_test).sum() / np.maximum(h_ref, h_test).sum())
    return out


@pytest.fixture(scope="module")
def uncut(tiled_scene, tmp_path_factory):
    jobs = _jobs(find_tiles([tiled_scene["whole"]]), tiled_scene, tmp_path_factory.mktemp("uncut"))
    reconstruct_tiles(jobs)
    return merged_results(jobs)[0]


@pytest.fixture(scope="module")
def cut(tiled_scene, tmp_path_factory):
    folder = tmp_path_factory.mktemp("cut")
    jobs = _jobs(find_tiles([tiled_scene["tiles"]]), tiled_scene, folder)
    summaries = reconstruct_tiles(jobs)
    return jobs, summaries, merged_results(jobs)[0]


def test_a_2x2_cut_gives_the_buildings_of_the_uncut_scene(tiled_scene, uncut, cut):
    jobs, summaries, models = cut
    assert [s["status"] for s in summaries] == ["done"] * 4
    assert tiled_scene["crossing"] >= 2            # buildings across the cuts are the point of the test
    assert len(models) == len(uncut) >= 6
    centroids = np.array([[m.footprint.centroid.x, m.footprint.centroid.y] for m in models])
    assert len(np.unique(np.round(centroids, 1), axis=0)) == len(models)        # no building twice
    iou = per_building_iou_3d(uncut, models, tiled_scene["scene"].truth_dtm)
    assert len(iou) == len(uncut) and min(iou.values()) >= 0.99, iou


def test_each_point_has_one_owner_tile():
    bounds = np.array([[0, 0, 10, 10], [10, 0, 20, 10]], float)
    assert owner_tile(np.array([[5, 5], [10, 5], [19.9, 9.9], [25, 5], [-3, 4]]), bounds).tolist() == [0, 1, 1, 1, 0]


def test_a_rerun_keeps_finished_tiles_and_redoes_a_changed_one(tiled_scene, cut):
    jobs, _, models = cut
    again = reconstruct_tiles(jobs)
    assert [s["status"] for s in again] == ["kept"] * 4
    os.remove(jobs[2].result_path)                  # a tile lost, as if killed while it ran
    again = reconstruct_tiles(jobs)
    assert [s["status"] for s in again] == ["kept", "kept", "done", "kept"]
    assert [m.footprint.wkt for m in merged_results(jobs)[0]] == [m.footprint.wkt for m in models]


def test_a_tile_that_fails_is_reported_and_the_others_finish(tiled_scene, tmp_path):
    from roofrecon.core.io.point_cloud_io import read_point_cloud, write_point_cloud

    tiles = find_tiles([tiled_scene["tiles"]])
    few = read_point_cloud(tiles[0].path)
    bad = tmp_path / "few.laz"
    write_point_cloud(str(bad), few.subset(np.arange(5)))   # five points far from everything: no ground
    far = find_tiles([str(bad)])[0]
    from dataclasses import replace as dc_replace
    far = dc_replace(far, bounds=tuple(np.add(far.bounds, (5000, 5000, 5000, 5000))))
    jobs = _jobs([far] + list(tiles[:1]), tiled_scene, tmp_path / "results")
    summaries = reconstruct_tiles(jobs)
    assert summaries[0]["status"] == "failed" and summaries[0]["reason"]
    assert summaries[1]["status"] == "done"


@pytest.mark.slow
def test_a_local_cluster_of_two_workers_gives_the_serial_result_and_survives_a_killed_worker(tiled_scene, cut,
                                                                                              tmp_path):
    pytest.importorskip("distributed")
    import signal

    from roofrecon.core.parallel import dask_client
    from roofrecon.core.progress import Progress

    _, _, serial = cut
    jobs = _jobs(find_tiles([tiled_scene["tiles"]]), tiled_scene, tmp_path / "dask")
    with dask_client(workers=2) as client:
        killed = []

        def kill_one(message):             # when the first tile is in, a worker dies mid-run
            if not killed and message.startswith("tile "):
                pid = next(iter(client.run(os.getpid).values()))
                os.kill(pid, signal.SIGKILL)
                killed.append(pid)

        summaries = reconstruct_tiles(jobs, client, Progress(log=kill_one))
    assert killed and sorted(s["index"] for s in summaries) == [0, 1, 2, 3]
    # a tile the killed worker had finished and written is redone elsewhere and found kept
    assert all(s["status"] in ("done", "kept") for s in summaries), [s["status"] for s in summaries]
    spread = merged_results(jobs)[0]
    assert [(m.building_id, m.status, m.footprint.wkt) for m in spread] == \
        [(m.building_id, m.status, m.footprint.wkt) for m in serial]


def test_a_job_expects_the_points_of_its_tile_and_buffer_from_the_headers():
    from roofrecon.core.tiles import Tile

    tiles = (Tile("a", (0.0, 0.0, 100.0, 100.0), 1000), Tile("b", (100.0, 0.0, 200.0, 100.0), 3000))
    assert TileJob(0, tiles, "", buffer_m=10.0).expected_points() == 1000 + 3000 * 0.1
    assert TileJob(1, tiles, "", buffer_m=0.0).expected_points() == 3000


def test_a_tile_is_decompressed_once_while_it_is_unchanged_and_among_the_latest(tiled_scene, monkeypatch):
    from roofrecon.core import tiles as T

    tiles = find_tiles([tiled_scene["tiles"]])
    T.forget_tile_points()
    first = T.read_tile_points(tiles[0], None)
    assert T.read_tile_points(tiles[0], None) is first and not first.xyz.flags.writeable
    stat = os.stat(tiles[0].path)
    os.utime(tiles[0].path, ns=(stat.st_atime_ns, stat.st_mtime_ns + 1))     # the file changed
    again = T.read_tile_points(tiles[0], None)
    assert again is not first and np.array_equal(again.xyz, first.xyz)
    monkeypatch.setattr(T, "TILE_CACHE_MB", 0.0)                             # room for the last read only
    T.read_tile_points(tiles[1], None)
    assert T.read_tile_points(tiles[0], None) is not again
    T.forget_tile_points()
