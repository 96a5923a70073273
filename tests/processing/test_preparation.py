"""The preparation algorithms through processing.run: one by one, chained in a model, over two tiles."""
from __future__ import annotations

import os

import numpy as np
import pytest

synthetic_scene = pytest.importorskip("roofrecon.core.synthetic.scene")


@pytest.fixture(scope="module")
def tile(tmp_path_factory):
    """A small synthetic tile on disk: points (LAZ) and the input building mask."""
    from roofrecon.core.io.point_cloud_io import write_point_cloud
    from roofrecon.core.raster import write_raster

    folder = tmp_path_factory.mktemp("tile")
    scene = synthetic_scene.generate_scene(seed=5, size_m=70.0)
    write_point_cloud(str(folder / "points.laz"), scene.cloud)
    write_raster(str(folder / "mask.tif"), scene.building_mask)
    return folder, scene


def run(name, params, feedback=None):
    import processing
    from qgis.core import QgsProcessingContext, QgsProcessingFeedback, QgsProject

    context = QgsProcessingContext()
    context.setProject(QgsProject.instance())
    return processing.run(f"roofrecon:{name}", params, context=context, feedback=feedback or QgsProcessingFeedback())


def test_three_stages_one_by_one(roofrecon_provider, tile, tmp_path):
    from qgis.core import QgsVectorLayer

    from roofrecon.core.point_cloud import CLUSTER_ID
    from roofrecon.core.io.point_cloud_io import read_point_cloud
    from roofrecon.core.raster import read_raster

    folder, scene = tile
    ground = run("groundfilter", {"POINTS": str(folder / "points.laz"), "OUTPUT_POINTS": str(tmp_path / "g.laz"),
                                  "MASK": str(folder / "mask.tif"), "OUTPUT_DTM": str(tmp_path / "dtm.tif")})
    dtm = read_raster(ground["OUTPUT_DTM"])
    assert dtm.valid().all() and dtm.crs_wkt
    x, y = dtm.cell_centers()
    truth = scene.truth_dtm.sample(np.c_[x.ravel(), y.ravel()])
    ok = np.isfinite(truth)
    assert np.mean(np.abs(dtm.array.ravel()[ok] - truth[ok]) < 1.0) > 0.95
    classified = read_point_cloud(ground["OUTPUT_POINTS"])
    assert 0.3 < np.mean(classified.classification == 2) < 0.95
    in_mask = read_raster(str(folder / "mask.tif")).sample(classified.xyz[:, :2], outside=0.0) > 0
    assert in_mask.any() and not np.any(classified.classification[in_mask] == 2)   # no ground under buildings

    out = run("extractbuildings", {"POINTS": ground["OUTPUT_POINTS"], "DTM": ground["OUTPUT_DTM"],
                                   "MASK": str(folder / "mask.tif"), "OUTPUT_POINTS": str(tmp_path / "b.laz"),
                                   "FOOTPRINTS": str(tmp_path / "footprints.gpkg")})
    buildings = read_point_cloud(out["OUTPUT_POINTS"])
    ids = buildings.extra[CLUSTER_ID]
    assert len(buildings) == len(scene.cloud) and ids.max() >= 0
    truth_building = buildings.extra["truth_building_id"] >= 0
    assert np.mean(truth_building[ids >= 0]) > 0.6    # the input mask has deliberate errors
    assert np.mean(ids[truth_building] >= 0) > 0.7
    layer = QgsVectorLayer(out["FOOTPRINTS"], "fp", "ogr")
    assert layer.isValid() and layer.featureCount() >= ids.max() + 1
    assert {"cluster_id", "n_points", "median_height"} <= set(layer.fields().names())

    smooth = run("smoothroofs", {"POINTS": out["OUTPUT_POINTS"], "OUTPUT_POINTS": str(tmp_path / "s.laz")})
    smoothed = read_point_cloud(smooth["OUTPUT_POINTS"])
    added = smoothed.synthetic
    assert len(smoothed) == len(buildings) + added.sum()
    assert np.all(smoothed.extra[CLUSTER_ID][added] >= 0) and np.all(smoothed.classification[added] == 6)
    roof = ids >= 0
    assert np.array_equal(smoothed.xyz[: len(buildings)][~roof], buildings.xyz[~roof])  # others unchanged
    assert np.abs(smoothed.xyz[: len(buildings)][roof, 2] - buildings.xyz[roof, 2]).max() > 0.01


def test_derived_mask_is_written_without_an_input_mask(roofrecon_provider, tile, tmp_path):
    from roofrecon.core.raster import read_raster

    folder, scene = tile
    out = run("extractbuildings", {"POINTS": str(folder / "points.laz"), "DTM": _truth_dtm(scene, tmp_path),
                                   "OUTPUT_POINTS": str(tmp_path / "b.laz"), "OUTPUT_MASK": str(tmp_path / "m.tif")})
    mask = read_raster(out["OUTPUT_MASK"])
    assert mask.array.dtype == np.uint8 and set(np.unique(mask.array)) <= {0, 1}
    x, y = mask.cell_centers()
    truth = scene.truth_mask.sample(np.c_[x.ravel(), y.ravel()], 0).reshape(x.shape) > 0
    derived = mask.array > 0
    assert (derived & truth).sum() / max(derived.sum(), 1) > 0.7
    assert (derived & truth).sum() / truth.sum() > 0.6


def _truth_dtm(scene, folder):
    from roofrecon.core.raster import write_raster

    path = str(folder / "truth_dtm.tif")
    return write_raster(path, scene.truth_dtm)


def test_mask_in_another_crs_is_refused_and_nothing_written(roofrecon_provider, tile, tmp_path):
    from qgis.core import QgsProcessingException

    from roofrecon.core.raster import Raster, write_raster

    folder, scene = tile
    m = scene.building_mask
    from rasterio.crs import CRS

    wkt = CRS.from_epsg(32612).to_wkt()  # the next UTM zone: same numbers, another place
    other = write_raster(str(tmp_path / "mask_32612.tif"), Raster(m.array, m.transform, wkt, None))
    target = tmp_path / "never.laz"
    with pytest.raises(QgsProcessingException, match="CRS|reproject"):
        run("extractbuildings", {"POINTS": str(folder / "points.laz"), "DTM": _truth_dtm(scene, tmp_path),
                                 "MASK": other, "OUTPUT_POINTS": str(target)})
    assert not target.exists()


def test_canceled_run_writes_nothing(roofrecon_provider, tile, tmp_path):
    from qgis.core import QgsProcessingException, QgsProcessingFeedback

    folder, _ = tile
    feedback = QgsProcessingFeedback()
    feedback.cancel()
    with pytest.raises(QgsProcessingException, match="Canceled"):
        run("groundfilter", {"POINTS": str(folder / "points.laz"), "OUTPUT_POINTS": str(tmp_path / "g.laz"),
                             "OUTPUT_DTM": str(tmp_path / "dtm.tif")}, feedback)
    assert not os.listdir(tmp_path)


def test_model_chain_over_two_tiles(roofrecon_provider, tmp_path):
    """A Graphical Modeler model of the three stages, run once per tile as batch mode does."""
    import processing
    from qgis.core import (QgsProcessingContext, QgsProcessingFeedback, QgsProcessingModelAlgorithm,
                           QgsProcessingModelChildAlgorithm, QgsProcessingModelChildParameterSource,
                           QgsProcessingModelOutput, QgsProcessingModelParameter, QgsProcessingParameterFile,
                           QgsProject)

    from roofrecon.core.io.point_cloud_io import read_point_cloud, write_point_cloud
    from roofrecon.qgis_compat import model_output_name

    model = QgsProcessingModelAlgorithm("preparation", "tests")
    model.addModelParameter(QgsProcessingParameterFile("points", "points"), QgsProcessingModelParameter("points"))

    def child(alg_id, cid, sources, output):
        c = QgsProcessingModelChildAlgorithm(f"roofrecon:{alg_id}")
        c.setChildId(cid)
        for name, source in sources.items():
            c.addParameterSources(name, [source])
        if output:
            out = QgsProcessingModelOutput(output, output)
            out.setChildOutputName("OUTPUT_POINTS")
            c.setModelOutputs({output: out})
        model.addChildAlgorithm(c)

    param = QgsProcessingModelChildParameterSource.fromModelParameter
    from_child = QgsProcessingModelChildParameterSource.fromChildOutput
    child("groundfilter", "ground", {"POINTS": param("points")}, None)
    child("extractbuildings", "extract", {"POINTS": from_child("ground", "OUTPUT_POINTS"),
                                          "DTM": from_child("ground", "OUTPUT_DTM")}, None)
    child("smoothroofs", "smooth", {"POINTS": from_child("extract", "OUTPUT_POINTS")}, "smoothed")
    name = model_output_name(model, "smooth", "smoothed")  # differs between 3.22 and 3.40
    for seed in (11, 12):  # two tiles
        scene = synthetic_scene.generate_scene(seed=seed, size_m=50.0)
        path = write_point_cloud(str(tmp_path / f"tile{seed}.laz"), scene.cloud)
        context = QgsProcessingContext()
        context.setProject(QgsProject.instance())
        result = processing.run(model, {"points": path, name: str(tmp_path / f"out{seed}.laz")},
                                context=context, feedback=QgsProcessingFeedback())
        out = read_point_cloud(result[name])
        assert len(out) >= len(scene.cloud) and (out.extra["cluster_id"] >= 0).any()


def test_ground_filter_through_qgis_process(qgis_process, tile, tmp_path):
    """Headless run; CSF's own printing must not spoil qgis_process's JSON output."""
    import json
    import subprocess

    exe, env = qgis_process
    folder, _ = tile
    proc = subprocess.run([exe, "run", "roofrecon:groundfilter", "--json", "--",
                           f"POINTS={folder / 'points.laz'}", f"OUTPUT_POINTS={tmp_path / 'g.laz'}",
                           f"OUTPUT_DTM={tmp_path / 'dtm.tif'}"], env=env, capture_output=True, text=True,
                          timeout=600)
    assert proc.returncode == 0, proc.stdout[-2000:] + proc.stderr[-2000:]
    assert "Configuring" not in proc.stdout
    results = json.loads(proc.stdout[proc.stdout.index("{"):])["results"]
    assert os.path.exists(results["OUTPUT_DTM"]) and os.path.exists(results["OUTPUT_POINTS"])


def test_flat_plane_gives_empty_but_valid_outputs(roofrecon_provider, tmp_path):
    """No point above the DTM: every algorithm says so and still writes valid files."""
    from qgis.core import QgsProcessingException, QgsVectorLayer

    from roofrecon.core.point_cloud import PointCloud
    from roofrecon.core.io.point_cloud_io import read_point_cloud, write_point_cloud

    rng = np.random.default_rng(0)
    xyz = np.c_[rng.uniform(0, 40, (6000, 2)) + [478000, 3638000], np.full(6000, 20.0)]
    path = write_point_cloud(str(tmp_path / "plane.laz"), PointCloud(xyz, crs_wkt=synthetic_scene.UTM11N_WKT))
    ground = run("groundfilter", {"POINTS": path, "OUTPUT_POINTS": str(tmp_path / "g.laz"),
                                  "OUTPUT_DTM": str(tmp_path / "dtm.tif")})
    assert np.all(read_point_cloud(ground["OUTPUT_POINTS"]).classification == 2)
    out = run("extractbuildings", {"POINTS": ground["OUTPUT_POINTS"], "DTM": ground["OUTPUT_DTM"],
                                   "OUTPUT_POINTS": str(tmp_path / "b.laz"), "OUTPUT_MASK": str(tmp_path / "m.tif"),
                                   "FOOTPRINTS": str(tmp_path / "fp.gpkg")})
    assert np.all(read_point_cloud(out["OUTPUT_POINTS"]).extra["cluster_id"] == -1)
    assert os.path.exists(out["OUTPUT_MASK"])
    assert QgsVectorLayer(out["FOOTPRINTS"], "fp", "ogr").featureCount() == 0
    with pytest.raises(QgsProcessingException, match="No building points"):
        run("smoothroofs", {"POINTS": out["OUTPUT_POINTS"], "OUTPUT_POINTS": str(tmp_path / "s.laz")})
    assert not (tmp_path / "s.laz").exists()
