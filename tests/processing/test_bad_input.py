"""Bad point cloud inputs give a QgsProcessingException naming the file and the problem, and no output."""
from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from qgis.core import QgsProcessingException

from roofrecon.core.point_cloud import PointCloud
from roofrecon.core.io.point_cloud_io import write_point_cloud


def _run_ground_filter(points, tmp_path, **extra):
    import processing
    params = {"POINTS": str(points), "OUTPUT_POINTS": str(tmp_path / "out.laz"),
              "OUTPUT_DTM": str(tmp_path / "dtm.tif")}
    params.update(extra)
    return processing.run("roofrecon:groundfilter", params)


def _assert_nothing_written(tmp_path):
    assert not (tmp_path / "out.laz").exists() and not (tmp_path / "dtm.tif").exists()


@pytest.mark.parametrize("name, content, message", [
    ("missing.laz", None, "not found"),
    ("empty.laz", b"", "empty"),
    ("garbage.laz", b"GARBAGE" * 100, "Cannot read"),
    ("nan.xyz", b"1 2 3\nnan 5 6\n7 8 9\n", "NaN"),
])
def test_bad_point_files_are_refused_by_name(roofrecon_provider, tmp_path, name, content, message):
    path = tmp_path / name
    if content is not None:
        path.write_bytes(content)
    with pytest.raises(QgsProcessingException) as err:
        _run_ground_filter(path, tmp_path)
    text = str(err.value)
    assert name in text or message == "not found"
    assert message in text
    _assert_nothing_written(tmp_path)


def test_cloud_without_crs_needs_the_crs_parameter(roofrecon_provider, tmp_path):
    rng = np.random.default_rng(0)
    xyz = np.column_stack([rng.random(3000) * 40 + 478000, rng.random(3000) * 40 + 3638000, rng.random(3000) * 0.2])
    path = write_point_cloud(str(tmp_path / "nocrs.laz"), PointCloud(xyz))
    with pytest.raises(QgsProcessingException, match="no CRS"):
        _run_ground_filter(path, tmp_path)
    _assert_nothing_written(tmp_path)
    result = _run_ground_filter(path, tmp_path, CRS="EPSG:32611")
    from roofrecon.core.raster import read_raster
    assert "UTM zone 11N" in read_raster(result["OUTPUT_DTM"]).crs_wkt


def test_stale_gdal_sidecars_go_when_the_dtm_is_replaced(roofrecon_provider, tmp_path):
    """Row 12: the old .aux.xml beside a replaced DTM made QGIS show the old statistics."""
    from roofrecon.core.synthetic.scene import generate_scene

    scene = generate_scene(seed=1, size_m=30.0, density_per_m2=2.0)
    path = write_point_cloud(str(tmp_path / "p.laz"), scene.cloud)
    dtm = tmp_path / "dtm.tif"
    for stale in (".aux.xml", ".ovr"):
        (tmp_path / ("dtm.tif" + stale)).write_text("statistics of an older raster")
    dtm.write_bytes(b"an older raster")
    _run_ground_filter(path, tmp_path)
    assert dtm.stat().st_size > 100
    assert not (tmp_path / "dtm.tif.aux.xml").exists() and not (tmp_path / "dtm.tif.ovr").exists()


def _bare_env(home, plugins):
    """The README recipe's environment in a clean shell: no PYTHONPATH or VIRTUAL_ENV, no venv or pyenv in PATH."""
    import os

    path = os.pathsep.join(p for p in os.environ.get("PATH", "/usr/bin:/bin").split(os.pathsep)
                           if ".venv" not in p and ".pyenv" not in p and "/work/" not in p)
    return {"HOME": str(home), "PATH": path, "QGIS_PLUGINPATH": str(plugins), "QT_QPA_PLATFORM": "offscreen",
            "PROJ_DATA": "/usr/share/proj"}


def _qgis_process_bin():
    import shutil

    exe = shutil.which("qgis_process.bin") or shutil.which("qgis_process")
    if exe is None:
        pytest.skip("qgis_process is not installed")
    return exe


def _headless_generatescene(plugins, home, folder):
    import subprocess

    exe, env = _qgis_process_bin(), _bare_env(home, plugins)
    enable = subprocess.run([exe, "plugins", "enable", "roofrecon"], env=env, capture_output=True, text=True,
                            timeout=300)
    assert enable.returncode == 0 or "already enabled" in enable.stdout, enable.stdout + enable.stderr
    return subprocess.run([exe, "run", "roofrecon:generatescene", "--", "SEED=3", "SIZE=40",
                           f"OUTPUT_FOLDER={folder}"], env=env, capture_output=True, text=True, timeout=300)


def test_readme_headless_recipe_in_a_clean_shell(tmp_path):
    """Row 13: the README's qgis_process recipe, exactly, with the plugin's own venv found without extra
    variables (laspy, lazrs and CSF are pip-installed there)."""
    import roofrecon

    if roofrecon.venv_site_packages() is None:
        pytest.skip("no .venv of this Python's version in the checkout")
    plugins = Path(roofrecon.__file__).parent.parent  # .build/plugins, as the recipe's QGIS_PLUGINPATH
    proc = _headless_generatescene(plugins, tmp_path / "home", tmp_path / "scene")
    assert proc.returncode == 0, proc.stdout[-2000:] + proc.stderr[-2000:]
    assert "Traceback" not in proc.stderr
    assert (tmp_path / "scene" / "points.laz").exists()


def test_missing_package_under_qgis_process_is_named(tmp_path):
    """The plugin installed without its venv, under a Python without laspy: the GUI's message, no traceback."""
    import os
    import subprocess

    import roofrecon

    repo = Path(roofrecon.__file__).resolve().parent
    has_laspy = subprocess.run(["/usr/bin/python3", "-c", "import laspy"], env=_bare_env(tmp_path, tmp_path),
                               capture_output=True)
    if has_laspy.returncode == 0:
        pytest.skip("the system Python has laspy")
    plugin = tmp_path / "plugins" / "roofrecon"
    plugin.mkdir(parents=True)
    for entry in os.listdir(repo):
        if entry not in (".venv", ".build", ".git"):
            (plugin / entry).symlink_to(repo / entry)
    proc = _headless_generatescene(tmp_path / "plugins", tmp_path / "home", tmp_path / "scene")
    output = proc.stdout + proc.stderr
    assert proc.returncode != 0
    assert "Missing Python packages: laspy" in output and "pip install" in output, output[-2000:]
    assert "Traceback" not in output
    assert not (tmp_path / "scene" / "points.laz").exists()
