"""A message listing the Python packages RoofRecon misses, shown once when the plugin loads."""
from __future__ import annotations

from qgis.core import Qgis
from qgis.PyQt.QtCore import QCoreApplication

from ..core.dependencies import install_hint, missing_dependencies


def tr(text):
    return QCoreApplication.translate("RoofRecon", text)


def warn_missing_dependencies(iface) -> bool:
    """Push a message bar warning when packages are missing; True when all are present."""
    missing = missing_dependencies()
    if not missing:
        return True
    names = ", ".join(f"{pip} ({purpose})" for _, pip, purpose in missing)
    iface.messageBar().pushMessage(
        "RoofRecon", tr("Missing Python packages: {}. {}").format(names, install_hint(missing)),
        level=Qgis.Warning, duration=0)
    return False
