"""Test set-up: import the checkout as the package `roofrecon` whatever its folder is called,
QGIS offscreen, and shared fixtures (real lidar samples, the synthetic roofs of tests/core, the
benchmark modules, processing, qgis_process, the official CityJSON validator)."""
from __future__ import annotations

import importlib
import importlib.util
import json
import os
import shutil
import subprocess
import sys
import sysconfig
from pathlib import Path
from typing import List, NamedTuple

import pytest

REPO = Path(__file__).resolve().parents[1]
PLUGINS = REPO / ".build" / "plugins"
SHARED_DATA = REPO.parent / "shared" / "data"
BENCHMARKS = REPO / "benchmarks"
CJVAL_CARGO = Path.home() / ".cargo" / "bin" / "cjval"

os.environ.setdefault("QT_QPA_PLATFORM", "offscreen")
os.environ.setdefault("PROJ_DATA", "/usr/share/proj")


def _link_plugin() -> None:
    """.build/plugins/roofrecon -> the checkout, so `import roofrecon` works under any folder name."""
    PLUGINS.mkdir(parents=True, exist_ok=True)
    link = PLUGINS / "roofrecon"
    if link.is_symlink() and link.resolve() != REPO:
        link.unlink()
    if not link.exists():
        link.symlink_to(REPO, target_is_directory=True)


_link_plugin()
# The checkout's own processing/ must never shadow QGIS's `processing` package: drop the
# checkout (and the '' that `python -m pytest` adds) from sys.path.
sys.path[:] = [p for p in sys.path if p not in ("", ".") and Path(p).resolve() != REPO]
if "processing" in sys.modules and str(REPO) in str(getattr(sys.modules["processing"], "__file__", "")):
    del sys.modules["processing"]
sys.path.insert(0, str(PLUGINS))
for qgis_plugins in ("/usr/share/qgis/python/plugins", "/usr/lib/qgis/python/plugins"):
    if os.path.isdir(qgis_plugins) and qgis_plugins not in sys.path:
        sys.path.append(qgis_plugins)
os.environ["QGIS_PLUGINPATH"] = str(PLUGINS)


@pytest.fixture(scope="session")
def shared_data() -> Path:
    """../shared/data, the real lidar samples; tests using it skip where it is absent."""
    if not SHARED_DATA.is_dir():
        pytest.skip("../shared/data is not present in this checkout")
    return SHARED_DATA


def _load_test_module(path: Path):
    """A helper file of tests/ as a module: --import-mode=importlib puts no test folder on sys.path.
    Registered in sys.modules under its file name, where its dataclasses look their module up."""
    if path.stem not in sys.modules:
        spec = importlib.util.spec_from_file_location(path.stem, path)
        module = importlib.util.module_from_spec(spec)
        sys.modules[path.stem] = module
        spec.loader.exec_module(module)
    return sys.modules[path.stem]


@pytest.fixture(scope="session")
def known_roofs():
    """tests/core/known_roofs.py: synthetic roofs with their true planes and labels."""
    return _load_test_module(REPO / "tests" / "core" / "known_roofs.py")


@pytest.fixture(scope="session")
def model_roofs():
    """tests/core/model_roofs.py: roofs as fitted primitives with their points, and a flat DTM."""
    return _load_test_module(REPO / "tests" / "core" / "model_roofs.py")


@pytest.fixture(scope="session")
def bench_module():
    """name -> the module benchmarks/<name>.py, imported as when run as a script (benchmarks/ on
    sys.path, for their imports of each other), without the BLAS/OpenMP thread pins that bench_ransac
    sets in the environment for its timings."""
    if str(BENCHMARKS) not in sys.path:
        sys.path.append(str(BENCHMARKS))

    def load(name):
        environ = dict(os.environ)
        try:
            return importlib.import_module(name)
        finally:
            os.environ.clear()
            os.environ.update(environ)
    return load


class CjvalReport(NamedTuple):
    valid: bool
    errors: List[str]
    warnings: List[str]


@pytest.fixture(scope="session")
def cjval():
    """path -> CjvalReport of the official CityJSON validator (cjval, installed by .ci/run where cargo
    is); tests using it skip where it is absent (as in the QGIS 3.40 root)."""
    exe = shutil.which("cjval") or (str(CJVAL_CARGO) if CJVAL_CARGO.is_file() else None)
    if exe is None:
        pytest.skip("cjval is not installed (cargo install cjval --features build-binary)")

    def validate(path) -> CjvalReport:
        run = subprocess.run([exe, "--report", str(path)], capture_output=True, text=True, timeout=300)
        # cjval exits 0 whether or not the file is valid: its JSON report says which
        assert run.returncode == 0, f"cjval could not check {path}: {run.stdout}{run.stderr}"
        report = json.loads(run.stdout)
        assert report.get("type") == "cjval_report", run.stdout[:1000]

        def found(kind):
            return [f"{check}: {e}" for check, r in report["checks"][kind].items() for e in r["errors"]]
        warnings = found("warnings") or (["has_warnings"] if report.get("has_warnings") else [])
        return CjvalReport(report["valid"] is True, found("errors"), warnings)
    return validate


@pytest.fixture
def roofrecon_provider(qgis_processing):
    """QGIS processing initialised with the RoofRecon provider registered (looked up afresh for each
    test: plugin load/unload tests remove it, and a cached wrapper would dangle)."""
    from qgis.core import QgsApplication

    from roofrecon.processing.provider import RoofReconProvider

    registry = QgsApplication.processingRegistry()
    provider = registry.providerById("roofrecon")
    if provider is None:
        provider = RoofReconProvider()
        registry.addProvider(provider)
        _PROVIDERS.append(provider)  # a strong reference, or Python deletes the registered provider
    return provider


_PROVIDERS = []


@pytest.fixture
def one_step_model(roofrecon_provider):
    """make(alg_id, static params) -> run(points file, output file): a Graphical Modeler model of one
    RoofRecon algorithm (model input `points`, its OUTPUT_POINTS as model output), run as batch mode does."""
    import processing
    from qgis.core import (QgsProcessingContext, QgsProcessingFeedback, QgsProcessingModelAlgorithm,
                           QgsProcessingModelChildAlgorithm, QgsProcessingModelChildParameterSource,
                           QgsProcessingModelOutput, QgsProcessingModelParameter, QgsProcessingParameterFile,
                           QgsProject)

    from roofrecon.qgis_compat import model_output_name

    def make(alg_id, static=None):
        model = QgsProcessingModelAlgorithm(alg_id, "tests")
        model.addModelParameter(QgsProcessingParameterFile("points", "points"), QgsProcessingModelParameter("points"))
        child = QgsProcessingModelChildAlgorithm(f"roofrecon:{alg_id}")
        child.setChildId("step")
        child.addParameterSources("POINTS", [QgsProcessingModelChildParameterSource.fromModelParameter("points")])
        for key, value in (static or {}).items():
            child.addParameterSources(key, [QgsProcessingModelChildParameterSource.fromStaticValue(value)])
        out = QgsProcessingModelOutput("out", "out")
        out.setChildOutputName("OUTPUT_POINTS")
        child.setModelOutputs({"out": out})
        model.addChildAlgorithm(child)
        name = model_output_name(model, "step", "out")  # differs between 3.22 and 3.40

        def run(points, out_path):
            context = QgsProcessingContext()
            context.setProject(QgsProject.instance())
            result = processing.run(model, {"points": points, name: out_path}, context=context,
                                    feedback=QgsProcessingFeedback())
            return result[name]
        return run
    return make


def clean_env() -> dict:
    """Environment for QGIS subprocesses: no pyenv first in PATH (qgis_process segfaults on it)."""
    env = dict(os.environ)
    env["PATH"] = os.pathsep.join(p for p in env.get("PATH", "").split(os.pathsep) if ".pyenv" not in p)
    env["QGIS_PLUGINPATH"] = str(PLUGINS)
    # qgis_process embeds the system Python: let it see the venv's pip packages (laspy, lazrs, CSF)
    env["PYTHONPATH"] = sysconfig.get_paths()["purelib"]
    return env


@pytest.fixture(scope="session")
def qgis_process(tmp_path_factory):
    """(command, env) to run qgis_process with the plugin enabled in a throw-away profile."""
    exe = shutil.which("qgis_process.bin") or shutil.which("qgis_process")
    if exe is None:
        for candidate in ("/usr/bin/qgis_process.bin", "/usr/lib/qgis/qgis_process.bin", "/usr/bin/qgis_process"):
            if os.path.exists(candidate):
                exe = candidate
                break
    if exe is None:
        pytest.skip("qgis_process is not installed")
    env = clean_env()
    home = tmp_path_factory.mktemp("qgis_home")
    env["HOME"] = str(home)
    env["QGIS_CUSTOM_CONFIG_PATH"] = str(home / "qgis-profile")  # never the user's profile
    env.pop("XDG_DATA_HOME", None)
    result = subprocess.run([exe, "plugins", "enable", "roofrecon"], env=env, capture_output=True,
                            text=True, timeout=300)
    assert result.returncode == 0 or "already enabled" in result.stdout + result.stderr, result.stdout + result.stderr
    return exe, env


@pytest.fixture(scope="session")
def tiled_scene(tmp_path_factory):
    """A 120 m synthetic scene as one LAZ and cut 2 x 2 into four, with its mask and the number of
    true buildings that cross a cut."""
    import numpy as np

    from roofrecon.core.io.point_cloud_io import write_point_cloud
    from roofrecon.core.raster import write_raster
    from roofrecon.core.synthetic.scene import generate_scene

    scene = generate_scene(seed=5, size_m=120)
    folder = tmp_path_factory.mktemp("tiled_scene")
    (folder / "whole").mkdir()
    (folder / "tiles").mkdir()
    cloud = scene.cloud
    write_point_cloud(str(folder / "whole" / "all.laz"), cloud)
    mid = cloud.xyz[:, :2].min(axis=0) + 60.0
    for i in (0, 1):
        for j in (0, 1):
            east, north = cloud.xyz[:, 0] >= mid[0], cloud.xyz[:, 1] >= mid[1]
            part = np.flatnonzero((east == bool(i)) & (north == bool(j)))
            write_point_cloud(str(folder / "tiles" / f"tile_{i}{j}.laz"), cloud.subset(part))
    write_raster(str(folder / "mask.tif"), scene.building_mask)
    crossing = sum(1 for b in scene.buildings
                   if b.footprint.bounds[0] < mid[0] < b.footprint.bounds[2]
                   or b.footprint.bounds[1] < mid[1] < b.footprint.bounds[3])
    return {"scene": scene, "whole": str(folder / "whole"), "tiles": str(folder / "tiles"),
            "mask": str(folder / "mask.tif"), "crossing": crossing}
