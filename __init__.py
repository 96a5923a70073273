"""RoofRecon QGIS plugin: 3D building models from satellite-image point clouds."""
import importlib.util
import os
import sys

# pip packages `make setup` puts in the checkout's venv; QGIS's own Python (qgis_process, the desktop) does not
# see them unless told.
VENV_PACKAGES = ("laspy", "lazrs", "CSF")


def venv_site_packages(plugin_dir: str = os.path.dirname(os.path.abspath(__file__))):
    """The checkout's .venv site-packages for this Python's version, or None when there is none."""
    path = os.path.join(plugin_dir, ".venv", "lib", f"python{sys.version_info[0]}.{sys.version_info[1]}",
                        "site-packages")
    return path if os.path.isdir(path) else None


def add_venv_packages() -> bool:
    """Append the checkout's venv to sys.path when one of its packages is missing (after QGIS's own paths,
    so the system's numpy, torch and QGIS win); True when it was added."""
    site = venv_site_packages()
    if site is None or site in sys.path:
        return False
    if all(importlib.util.find_spec(name) is not None for name in VENV_PACKAGES):
        return False
    sys.path.append(site)
    importlib.invalidate_caches()
    return True


add_venv_packages()


def classFactory(iface):  # noqa: N802 (QGIS API name)
    from .plugin import RoofReconPlugin
    return RoofReconPlugin(iface)
