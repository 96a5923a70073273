"""The RoofRecon Processing provider.

Algorithms are discovered: every module in this package that defines
ALGORITHMS (a list of algorithm classes) contributes them, so a new stage
needs no edit here. Graphical Modeler models shipped in processing/models/
appear in the toolbox too.
"""
from __future__ import annotations

import glob
import importlib
import os
import pkgutil

from qgis.core import QgsApplication, QgsMessageLog, QgsProcessingModelAlgorithm, QgsProcessingProvider
from qgis.PyQt.QtCore import QCoreApplication
from qgis.PyQt.QtGui import QIcon

PROVIDER_ID = "roofrecon"
_HERE = os.path.dirname(os.path.abspath(__file__))


def algorithm_classes():
    """All algorithm classes of the package's modules, in module order."""
    classes = []
    for info in sorted(pkgutil.iter_modules([_HERE]), key=lambda m: m.name):
        if info.name in ("provider", "common", "layers"):
            continue
        module = importlib.import_module(f"{__package__}.{info.name}")
        classes.extend(getattr(module, "ALGORITHMS", []))
    return classes


class RoofReconProvider(QgsProcessingProvider):
    def id(self):
        return PROVIDER_ID

    def name(self):
        return "RoofRecon"

    def longName(self):
        return QCoreApplication.translate("RoofRecon", "RoofRecon: 3D buildings from satellite point clouds")

    def icon(self):
        return QIcon(os.path.join(os.path.dirname(_HERE), "icon.svg"))

    def load(self):
        # Models resolve their child algorithms through the registry, which knows this provider only
        # after load(): add them in a second pass once the provider is registered.
        QgsApplication.processingRegistry().providerAdded.connect(self._registered)
        return super().load()

    def _registered(self, provider_id):
        if provider_id == self.id():
            QgsApplication.processingRegistry().providerAdded.disconnect(self._registered)
            self.refreshAlgorithms()

    def loadAlgorithms(self):
        for cls in algorithm_classes():
            self.addAlgorithm(cls())
        if QgsApplication.processingRegistry().providerById(self.id()) is None:
            return
        for path in sorted(glob.glob(os.path.join(_HERE, "models", "*.model3"))):
            model = QgsProcessingModelAlgorithm()
            if model.fromFile(path):
                self.addAlgorithm(model)
            else:
                QgsMessageLog.logMessage(f"Cannot load model {path}", "RoofRecon")
