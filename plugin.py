"""RoofRecon plugin entry: provider registration, menu entry, toolbar button, translations."""
from __future__ import annotations

import os

from qgis.core import QgsApplication, QgsSettings
from qgis.PyQt.QtCore import QCoreApplication, QTranslator
from qgis.PyQt.QtGui import QIcon

from .processing.provider import RoofReconProvider

PLUGIN_DIR = os.path.dirname(os.path.abspath(__file__))
MAIN_ALGORITHM = "roofrecon:reconstruct"
DEMO_ALGORITHM = "roofrecon:generatescene"


def load_translation():
    """Install the .qm matching the QGIS locale (e.g. i18n/roofrecon_fr.qm); None when there is none."""
    locale = (QgsSettings().value("locale/userLocale", "") or "")[:2]
    path = os.path.join(PLUGIN_DIR, "i18n", f"roofrecon_{locale}.qm")
    if not locale or not os.path.exists(path):
        return None
    translator = QTranslator()
    if translator.load(path):
        QCoreApplication.installTranslator(translator)
        return translator
    return None


class RoofReconPlugin:
    def __init__(self, iface):
        self.iface = iface
        self.provider = None
        self.actions = []
        self.translator = load_translation()

    def tr(self, text):
        return QCoreApplication.translate("RoofRecon", text)

    def initProcessing(self):  # noqa: N802 (QGIS API); called by qgis_process too, without iface
        self.provider = RoofReconProvider()
        QgsApplication.processingRegistry().addProvider(self.provider)

    def initGui(self):  # noqa: N802
        from qgis.PyQt.QtWidgets import QAction

        self.initProcessing()
        icon = QIcon(os.path.join(PLUGIN_DIR, "icon.svg"))
        for text, algorithm, on_toolbar in (
            (self.tr("Reconstruct buildings…"), MAIN_ALGORITHM, True),
            (self.tr("Generate synthetic satellite scene…"), DEMO_ALGORITHM, False),
        ):
            action = QAction(icon, text, self.iface.mainWindow())
            action.setObjectName(f"roofrecon_{algorithm.split(':')[1]}")
            action.triggered.connect(lambda _checked=False, a=algorithm: self.open_algorithm(a))
            self.iface.addPluginToMenu("&RoofRecon", action)
            if on_toolbar:
                self.iface.addToolBarIcon(action)
            self.actions.append(action)
        from .ui.dependency_dialog import warn_missing_dependencies
        warn_missing_dependencies(self.iface)

    def open_algorithm(self, algorithm_id):
        import processing
        from qgis.core import QgsApplication as App
        if App.processingRegistry().algorithmById(algorithm_id) is None:
            algorithm_id = DEMO_ALGORITHM
        processing.execAlgorithmDialog(algorithm_id)

    def unload(self):
        for action in self.actions:
            self.iface.removePluginMenu("&RoofRecon", action)
            self.iface.removeToolBarIcon(action)
            action.deleteLater()
        self.actions = []
        if self.provider is not None:
            QgsApplication.processingRegistry().removeProvider(self.provider)
            self.provider = None
        if self.translator is not None:
            QCoreApplication.removeTranslator(self.translator)
            self.translator = None
