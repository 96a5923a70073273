"""Which of the Python packages the method needs are missing, with how to install them."""
from __future__ import annotations

import importlib.util
from typing import List, Tuple

# (import name, pip name, what needs it)
REQUIRED = (
    ("numpy", "numpy", "everything"),
    ("scipy", "scipy", "neighbourhoods, clustering, interpolation"),
    ("laspy", "laspy[lazrs]", "LAS/LAZ reading and writing"),
    ("lazrs", "lazrs", "LAZ compression"),
    ("rasterio", "rasterio", "GeoTIFF rasters"),
    ("shapely", "shapely", "roof polygons"),
    ("mapbox_earcut", "mapbox-earcut", "polygon triangulation"),
    ("CSF", "cloth-simulation-filter", "ground filter"),
    ("threadpoolctl", "threadpoolctl", "the ground filter's cloth on one thread, the same every run"),
    ("torch", "torch", "roof shape segmentation"),
    ("open3d", "open3d", "PLY reading"),
)


def missing_dependencies() -> List[Tuple[str, str, str]]:
    """(import name, pip name, purpose) of every required package that cannot be imported."""
    return [entry for entry in REQUIRED if importlib.util.find_spec(entry[0]) is None]


def install_hint(missing) -> str:
    names = " ".join(pip for _, pip, _ in missing)
    return (f"Install the missing Python packages into the Python that QGIS uses: "
            f"python -m pip install {names}  (on Debian/Ubuntu the packages python3-torch, "
            f"python3-open3d, python3-rasterio, python3-scipy, python3-shapely, python3-mapbox-earcut exist too)")


# What every algorithm needs (reading and writing LAS/LAZ and GeoTIFF); stages add their own (CSF, torch).
BASE_IMPORTS = ("numpy", "scipy", "laspy", "lazrs", "rasterio", "shapely", "mapbox_earcut")


def dependency_problem(import_names) -> "str | None":
    """The message naming the packages among `import_names` that cannot be imported, or None."""
    wanted = set(import_names)
    missing = [entry for entry in missing_dependencies() if entry[0] in wanted]
    if not missing:
        return None
    names = ", ".join(f"{pip} ({purpose})" for _, pip, purpose in missing)
    return f"Missing Python packages: {names}. {install_hint(missing)}"
