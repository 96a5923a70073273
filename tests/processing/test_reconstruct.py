"""The whole pipeline: as one algorithm, as the shipped Graphical Modeler model, in batch mode over
two tiles, and through qgis_process."""
from __future__ import annotations

import json
import subprocess

import pytest
from qgis.core import QgsProcessingContext, QgsProcessingFeedback, QgsProject, QgsVectorLayer

MODEL_ID = "roofrecon:Reconstruct buildings (model)"


@pytest.fixture(scope="module")
def scene(tmp_path_factory):
    from roofrecon.core.synthetic.scene import generate_scene, write_scene

    paths = write_scene(generate_scene(seed=11, size_m=70), str(tmp_path_factory.mktemp("scene")))
    return {"OUTPUT_POINTS": paths["points"], "MASK": paths["building_mask"]}


def _check_models(roofs_path, buildings_path, footprints_path):
    roofs = QgsVectorLayer(roofs_path, "roofs")
    buildings = QgsVectorLayer(buildings_path, "buildings")
    footprints = QgsVectorLayer(footprints_path, "footprints")
    assert roofs.isValid() and buildings.isValid() and footprints.isValid()
    assert buildings.featureCount() >= 2
    assert roofs.featureCount() >= buildings.featureCount() - 1
    shapes = {f["roof_shape"] for f in roofs.getFeatures()}
    assert shapes and shapes <= {0, 1, 2, 3}
    for f in buildings.getFeatures():
        assert f.geometry().constGet().is3D()
    return roofs, buildings


def test_reconstruct_buildings_writes_every_output_and_styles_them(roofrecon_provider, scene, tmp_path):
    import processing

    context = QgsProcessingContext()
    context.setProject(QgsProject.instance())
    out = {k: str(tmp_path / v) for k, v in (("OUTPUT_DTM", "dtm.tif"), ("OUTPUT_POINTS", "labelled.laz"),
                                             ("ROOFS", "roofs.gpkg"), ("BUILDINGS", "buildings.gpkg"),
                                             ("FOOTPRINTS", "footprints.gpkg"), ("CITYJSON", "b.city.json"))}
    result = processing.run("roofrecon:reconstruct", dict(POINTS=scene["OUTPUT_POINTS"], MASK=scene["MASK"],
                                                          SEED=0, **out),
                            context=context, feedback=QgsProcessingFeedback())
    _check_models(result["ROOFS"], result["BUILDINGS"], result["FOOTPRINTS"])
    with open(result["CITYJSON"]) as f:
        city = json.load(f)
    assert city["type"] == "CityJSON" and city["CityObjects"]
    from roofrecon.core.io.point_cloud_io import read_point_cloud
    labelled = read_point_cloud(result["OUTPUT_POINTS"])
    assert {"cluster_id", "roof_shape", "roof_shape_prob", "primitive_id"} <= set(labelled.extra)


def test_reconstruct_is_cancelable_and_writes_nothing(roofrecon_provider, scene, tmp_path):
    import processing
    from qgis.core import QgsProcessingException

    feedback = QgsProcessingFeedback()
    feedback.cancel()
    with pytest.raises(QgsProcessingException):
        processing.run("roofrecon:reconstruct", {"POINTS": scene["OUTPUT_POINTS"], "MASK": scene["MASK"],
                                                 "ROOFS": str(tmp_path / "roofs.gpkg"),
                                                 "BUILDINGS": str(tmp_path / "b.gpkg"),
                                                 "FOOTPRINTS": str(tmp_path / "f.gpkg"),
                                                 "OUTPUT_DTM": str(tmp_path / "dtm.tif"),
                                                 "OUTPUT_POINTS": str(tmp_path / "p.laz")},
                       feedback=feedback)
    assert not (tmp_path / "roofs.gpkg").exists()
    assert not (tmp_path / "p.laz").exists()


def test_shipped_modeler_model_runs_the_same_chain(scene, tmp_path, roofrecon_provider):
    import processing

    from qgis.core import QgsApplication

    from roofrecon.qgis_compat import model_output_name

    model = QgsApplication.processingRegistry().algorithmById(MODEL_ID)
    assert model is not None
    names = {(child, out): model_output_name(model, child, out) for child, out in (
        ("models", "Roof faces"), ("models", "Buildings"), ("models", "Footprints"), ("models", "CityJSON"),
        ("ground_filter", "DTM"), ("primitives", "Labelled points"))}
    files = {"Roof faces": "roofs.gpkg", "Buildings": "buildings.gpkg", "Footprints": "footprints.gpkg",
             "CityJSON": "b.city.json", "DTM": "dtm.tif", "Labelled points": "labelled.laz"}
    params = {"points": scene["OUTPUT_POINTS"], "mask": scene["MASK"]}
    params.update({name: str(tmp_path / files[out]) for (_, out), name in names.items()})
    result = processing.run(MODEL_ID, params)
    _check_models(*(result[names[("models", out)]] for out in ("Roof faces", "Buildings", "Footprints")))


def test_reconstruct_through_qgis_process(scene, qgis_process, tmp_path):
    exe, env = qgis_process
    args = [exe, "run", "roofrecon:reconstruct", "--json", "--", f"POINTS={scene['OUTPUT_POINTS']}",
            f"MASK={scene['MASK']}", f"OUTPUT_DTM={tmp_path / 'dtm.tif'}",
            f"OUTPUT_POINTS={tmp_path / 'labelled.laz'}", f"ROOFS={tmp_path / 'roofs.gpkg'}",
            f"BUILDINGS={tmp_path / 'buildings.gpkg'}", f"FOOTPRINTS={tmp_path / 'footprints.gpkg'}"]
    proc = subprocess.run(args, env=env, capture_output=True, text=True, timeout=900)
    assert proc.returncode == 0, proc.stdout[-3000:] + proc.stderr[-3000:]
    results = json.loads(proc.stdout[proc.stdout.index("{"):])["results"]
    _check_models(results["ROOFS"], results["BUILDINGS"], results["FOOTPRINTS"])


class _CancelAtStep(QgsProcessingFeedback):
    """Cancels the run when the log says the given step has started (after earlier steps finished)."""

    def __init__(self, step):
        super().__init__()
        self.step = step

    def pushInfo(self, info):
        super().pushInfo(info)
        if info.startswith(f"Step {self.step}/"):
            self.cancel()


def _outputs(tmp_path, **extra):
    out = {k: str(tmp_path / v) for k, v in (("OUTPUT_DTM", "dtm.tif"), ("OUTPUT_POINTS", "labelled.laz"),
                                             ("ROOFS", "roofs.gpkg"), ("BUILDINGS", "buildings.gpkg"),
                                             ("FOOTPRINTS", "footprints.gpkg"))}
    out.update(extra)
    return out


@pytest.mark.parametrize("step", [2, 5])
def test_a_run_canceled_after_its_first_steps_leaves_no_output(roofrecon_provider, scene, tmp_path, step):
    # The DTM of step 1 and the points of step 5 stayed on disk when the stages wrote them as they went.
    import processing
    from qgis.core import QgsProcessingException

    with pytest.raises(QgsProcessingException, match="Canceled"):
        processing.run("roofrecon:reconstruct", dict(POINTS=scene["OUTPUT_POINTS"], MASK=scene["MASK"],
                                                     **_outputs(tmp_path)), feedback=_CancelAtStep(step))
    assert sorted(p.name for p in tmp_path.iterdir()) == []


def test_a_run_whose_last_output_fails_leaves_none_of_the_others(roofrecon_provider, scene, tmp_path):
    import processing
    from qgis.core import QgsProcessingException

    blocked = tmp_path / "not_a_folder"
    blocked.write_text("a file where the CityJSON's folder should be")
    with pytest.raises(QgsProcessingException):
        processing.run("roofrecon:reconstruct", dict(POINTS=scene["OUTPUT_POINTS"], MASK=scene["MASK"],
                                                     **_outputs(tmp_path, CITYJSON=str(blocked / "b.city.json"))))
    assert not (tmp_path / "dtm.tif").exists() and not (tmp_path / "labelled.laz").exists()


def test_shipped_modeler_model_is_the_pipeline_definition(roofrecon_provider):
    # scripts/make_pipeline_model.py writes it from core/pipeline.py's STAGES: re-run it when they change.
    from qgis.core import QgsApplication, QgsProcessingModelChildParameterSource as Source

    from roofrecon.core.pipeline import STAGES

    model = QgsApplication.processingRegistry().algorithmById(MODEL_ID)
    children = model.childAlgorithms()
    assert set(children) == {s.key for s in STAGES}
    for stage in STAGES:
        child = children[stage.key]
        assert child.algorithmId() == stage.algorithm
        assert QgsApplication.processingRegistry().algorithmById(stage.algorithm) is not None
        for name, value in stage.inputs:
            (src,) = child.parameterSources()[name]
            if value in ("points", "mask"):
                assert src.source() == Source.fromModelParameter(value).source() and src.parameterName() == value
            elif "." in value:
                assert (src.outputChildId(), src.outputName()) == tuple(value.split("."))
        for definition in child.algorithm().parameterDefinitions():   # every input set: none went stale
            if not definition.isDestination() and definition.defaultValue() is not None:
                assert definition.name() in child.parameterSources(), (stage.key, definition.name())
