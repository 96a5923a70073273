"""'Reconstruct tiles' through processing.run (one process) and qgis_process (a real Dask LocalCluster
of two workers started from qgis_process)."""
from __future__ import annotations

import glob
import json
import os
import subprocess

import pytest
from qgis.core import QgsVectorLayer


def _outputs(tmp_path):
    return {"ROOFS": str(tmp_path / "roofs.gpkg"), "BUILDINGS": str(tmp_path / "buildings.gpkg"),
            "FOOTPRINTS": str(tmp_path / "footprints.gpkg"), "SUMMARY": str(tmp_path / "summary.gpkg"),
            "CITYJSON": str(tmp_path / "city.json"), "RESULTS_FOLDER": str(tmp_path / "tiles_done")}


def test_reconstruct_tiles_gives_one_set_of_buildings_and_a_summary(roofrecon_provider, tiled_scene, tmp_path):
    import processing

    tiles = sorted(glob.glob(os.path.join(tiled_scene["tiles"], "*.laz")))
    result = processing.run("roofrecon:reconstructtiles", dict(
        TILES=tiles, MASK=tiled_scene["mask"], BUFFER=20.0, WORKERS=1, **_outputs(tmp_path)))
    buildings = QgsVectorLayer(result["BUILDINGS"], "b")
    summary = QgsVectorLayer(result["SUMMARY"], "s")
    assert buildings.isValid() and buildings.featureCount() >= 6
    ids = [f["building_id"] for f in buildings.getFeatures()]
    assert sorted(ids) == list(range(len(ids)))              # one id per building over the whole mosaic
    rows = {f["tile"]: f["status"] for f in summary.getFeatures()}
    assert sorted(rows) == sorted(os.path.basename(t) for t in tiles) and set(rows.values()) == {"done"}
    roofs = QgsVectorLayer(result["ROOFS"], "r")
    assert {f["building_id"] for f in roofs.getFeatures()} <= set(ids)
    city = json.load(open(result["CITYJSON"]))
    assert len([o for o in city["CityObjects"].values() if o["type"] == "Building"]) == len(ids)
    # the folder as input, run again: every tile kept
    (tmp_path / "again").mkdir()
    outputs = dict(_outputs(tmp_path / "again"), RESULTS_FOLDER=str(tmp_path / "tiles_done"))
    again = processing.run("roofrecon:reconstructtiles", dict(
        TILES=[tiled_scene["tiles"]], MASK=tiled_scene["mask"], BUFFER=20.0, WORKERS=1, **outputs))
    statuses = {f["status"] for f in QgsVectorLayer(again["SUMMARY"], "s").getFeatures()}
    assert statuses == {"kept"} and QgsVectorLayer(again["BUILDINGS"], "b").featureCount() == len(ids)


def test_reconstruct_tiles_refuses_what_is_no_tile(roofrecon_provider, tmp_path):
    import processing
    from qgis.core import QgsProcessingException

    (tmp_path / "notes.txt").write_text("not a point cloud")
    with pytest.raises(QgsProcessingException, match="not a LAS/LAZ"):
        processing.run("roofrecon:reconstructtiles", dict(TILES=[str(tmp_path / "notes.txt")], **_outputs(tmp_path)))
    assert not (tmp_path / "buildings.gpkg").exists()


@pytest.mark.slow
def test_reconstruct_tiles_on_a_local_dask_cluster_through_qgis_process(qgis_process, tiled_scene, tmp_path):
    exe, env = qgis_process
    args = [exe, "run", "roofrecon:reconstructtiles", "--json", "--", f"TILES={tiled_scene['tiles']}",
            f"MASK={tiled_scene['mask']}", "BUFFER=20", "WORKERS=2"] + [f"{k}={v}" for k, v in _outputs(tmp_path).items()]
    proc = subprocess.run(args, env=env, capture_output=True, text=True, timeout=900)
    assert proc.returncode == 0, proc.stdout[-3000:] + proc.stderr[-3000:]
    assert "Traceback" not in proc.stderr
    results = json.loads(proc.stdout[proc.stdout.index("{"):])["results"]
    assert QgsVectorLayer(results["BUILDINGS"], "b").featureCount() >= 6
    statuses = [f["status"] for f in QgsVectorLayer(results["SUMMARY"], "s").getFeatures()]
    assert statuses == ["done"] * 4
