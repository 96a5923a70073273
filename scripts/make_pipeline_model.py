"""Write processing/models/reconstruct_buildings.model3: the pipeline as a Graphical Modeler model.

The model chains the stage algorithms of core/pipeline.py's STAGES, in their order and with their
inputs, as "Reconstruct buildings" runs them, so users can open it in the modeler and change any
stage's parameters. Re-run this script when a stage's parameters change:
  QT_QPA_PLATFORM=offscreen .venv/bin/python scripts/make_pipeline_model.py
"""
from __future__ import annotations

import os
import sys

REPO = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
OUT = os.path.join(REPO, "processing", "models", "reconstruct_buildings.model3")


def build_model():
    from qgis.core import (
        QgsProcessingModelAlgorithm,
        QgsProcessingModelChildAlgorithm,
        QgsProcessingModelChildParameterSource as Source,
        QgsProcessingModelOutput,
        QgsProcessingModelParameter,
        QgsProcessingParameterFile,
        QgsProcessingParameterRasterLayer,
    )
    from qgis.PyQt.QtCore import QPointF

    model = QgsProcessingModelAlgorithm("Reconstruct buildings (model)", "Pipeline", "pipeline")
    model.setHelpContent({"ALG_DESC": "The RoofRecon pipeline as an editable Graphical Modeler model: "
                                      "ground filter, building points, smoothing, roof shapes, primitives, "
                                      "3D models. Open it in the modeler to tune any stage."})
    # The model's input is a file on every build, while its steps' POINTS is a point cloud layer where QGIS
    # opens point cloud files (processing.common.add_points_parameter). The .model3 is one file for all
    # builds, and a model input of type point cloud layer would refuse, through QGIS's own check, every
    # LAS/LAZ that no provider opens: all of them on Debian 12's 3.22, plain LAZ on Debian 13's 3.40 (COPC
    # but no PDAL). A file input works on both, and the steps take the path it hands them.
    points = QgsProcessingParameterFile("points", "Point cloud (LAS/LAZ/PLY/XYZ)",
                                        fileFilter="Point clouds (*.las *.laz *.ply *.xyz *.txt *.csv)")
    mask = QgsProcessingParameterRasterLayer("mask", "Building mask (empty: derive one)", optional=True)
    for i, definition in enumerate((points, mask)):
        p = QgsProcessingModelParameter(definition.name())
        p.setPosition(QPointF(120, 80 + 90 * i))
        model.addModelParameter(definition, p)

    def child(child_id, algorithm, x, y, sources, outputs=()):
        c = QgsProcessingModelChildAlgorithm(algorithm)
        c.setChildId(child_id)
        c.setDescription(child_id.replace("_", " "))
        c.setPosition(QPointF(x, y))
        for name, source in sources.items():
            c.addParameterSources(name, [source])
        # every other input at the stage's own default, so the model shows (and validates) them
        for definition in c.algorithm().parameterDefinitions():
            if definition.isDestination() or definition.name() in sources or definition.defaultValue() is None:
                continue
            c.addParameterSources(definition.name(), [Source.fromStaticValue(definition.defaultValue())])
        model_outputs = {}
        for name, title in outputs:
            out = QgsProcessingModelOutput(title)
            out.setChildId(child_id)
            out.setChildOutputName(name)
            model_outputs[title] = out
        c.setModelOutputs(model_outputs)
        model.addChildAlgorithm(c)
        return c

    from roofrecon.core.pipeline import STAGES

    def source(value):
        if value in ("points", "mask"):
            return Source.fromModelParameter(value)
        if value == "seed":
            return Source.fromStaticValue(0)
        stage, output = value.split(".")
        return Source.fromChildOutput(stage, output)

    for k, stage in enumerate(STAGES):
        child(stage.key, stage.algorithm, 400, 80 + 120 * k, {name: source(v) for name, v in stage.inputs},
              stage.results)
    model.updateDestinationParameters()
    return model


def main():
    from qgis.core import QgsApplication

    sys.path.insert(0, os.path.join(REPO, ".build", "plugins"))
    sys.path.append("/usr/share/qgis/python/plugins")
    app = QgsApplication([], False)
    app.initQgis()
    from processing.core.Processing import Processing
    Processing.initialize()
    from roofrecon.processing.provider import RoofReconProvider
    provider = RoofReconProvider()  # keep a reference: PyQGIS would collect it
    QgsApplication.processingRegistry().addProvider(provider)
    model = build_model()
    ok, problems = model.validate()
    if not ok:
        sys.exit("model does not validate: " + "; ".join(problems))
    os.makedirs(os.path.dirname(OUT), exist_ok=True)
    if not model.toFile(OUT):
        sys.exit(f"cannot write {OUT}")
    print(OUT)


if __name__ == "__main__":
    main()
