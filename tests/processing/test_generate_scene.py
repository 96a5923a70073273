"""The demo scene algorithm, through processing.run and through qgis_process."""
from __future__ import annotations

import json
import os
import subprocess

import numpy as np
import pytest

pytest.importorskip("roofrecon.core.synthetic.scene")


def test_generate_scene_writes_points_mask_and_truth(roofrecon_provider, tmp_path):
    import processing
    from qgis.core import QgsProcessingContext, QgsProcessingFeedback, QgsProject, QgsRasterLayer

    from roofrecon.core.io.point_cloud_io import read_point_cloud

    context = QgsProcessingContext()
    context.setProject(QgsProject.instance())
    result = processing.run("roofrecon:generatescene",
                            {"SEED": 4, "SIZE": 60, "OUTPUT_FOLDER": str(tmp_path / "scene")},
                            context=context, feedback=QgsProcessingFeedback())
    cloud = read_point_cloud(result["OUTPUT_POINTS"])
    assert cloud.crs_wkt and cloud.has_rgb
    assert {"truth_roof_shape", "truth_building_id"} <= set(cloud.extra)
    assert 60 * 60 * 2 < len(cloud) < 60 * 60 * 12
    for key in ("MASK", "TRUTH_DSM", "TRUTH_DTM", "TRUTH_MASK"):
        layer = QgsRasterLayer(result[key], key)
        assert layer.isValid(), key
        assert layer.crs().isValid()
    # the rasters and outlines are queued for loading into the project
    assert len(context.layersToLoadOnCompletion()) >= 5


def test_same_seed_gives_identical_scene_files(roofrecon_provider, tmp_path):
    import processing

    from roofrecon.core.io.point_cloud_io import read_point_cloud

    a = processing.run("roofrecon:generatescene", {"SEED": 9, "SIZE": 40, "OUTPUT_FOLDER": str(tmp_path / "a")})
    b = processing.run("roofrecon:generatescene", {"SEED": 9, "SIZE": 40, "OUTPUT_FOLDER": str(tmp_path / "b")})
    np.testing.assert_array_equal(read_point_cloud(a["OUTPUT_POINTS"]).xyz, read_point_cloud(b["OUTPUT_POINTS"]).xyz)


def test_generate_scene_through_qgis_process(qgis_process, tmp_path):
    exe, env = qgis_process
    out = tmp_path / "scene"
    proc = subprocess.run([exe, "run", "roofrecon:generatescene", "--json", "--", "SEED=2", "SIZE=40",
                           f"OUTPUT_FOLDER={out}"], env=env, capture_output=True, text=True, timeout=600)
    assert proc.returncode == 0, proc.stdout[-2000:] + proc.stderr[-2000:]
    results = json.loads(proc.stdout[proc.stdout.index("{"):])["results"]
    assert os.path.exists(results["OUTPUT_POINTS"])
    assert os.path.exists(results["TRUTH_DSM"])


def test_noise_model_and_scene_kind_parameters(roofrecon_provider, tmp_path):
    """NOISE_MODEL picks a preset (its density unless DENSITY is set), SCENE_KIND the roof kinds."""
    import processing

    from roofrecon.core.io.point_cloud_io import read_point_cloud
    from roofrecon.core.synthetic.layout import SCENE_KINDS
    from roofrecon.core.synthetic.noise_models import PRESETS

    sharp = list(PRESETS).index("sharp")
    residential = list(SCENE_KINDS).index("residential")
    result = processing.run("roofrecon:generatescene", {
        "SEED": 3, "SIZE": 50, "NOISE_MODEL": sharp, "SCENE_KIND": residential,
        "OUTPUT_FOLDER": str(tmp_path / "sharp")})
    assert abs(len(read_point_cloud(result["OUTPUT_POINTS"])) / 50 ** 2 - 7.0) < 0.5
    with open(result["TRUTH_BUILDINGS"]) as f:
        kinds = {feature["properties"]["roof_kind"] for feature in json.load(f)["features"]}
    assert kinds and kinds <= {"gable", "hip", "shed"}
    dense = processing.run("roofrecon:generatescene", {
        "SEED": 3, "SIZE": 50, "NOISE_MODEL": sharp, "DENSITY": 3.0, "OUTPUT_FOLDER": str(tmp_path / "d")})
    assert abs(len(read_point_cloud(dense["OUTPUT_POINTS"])) / 50 ** 2 - 3.0) < 0.3
