"""What every RoofRecon algorithm shares: the base class, parameter conversions, core error handling.

Algorithms stay thin: declare parameters, convert them here, call core, write outputs here.
"""
from __future__ import annotations

import os
from contextlib import contextmanager
from typing import Iterable, List, Optional, Tuple

from qgis.core import (
    QgsCoordinateReferenceSystem,
    QgsFeature,
    QgsFeatureSink,
    QgsField,
    QgsFields,
    QgsMapLayer,
    QgsProcessingAlgorithm,
    QgsProcessingException,
    QgsProcessingParameterCrs,
    QgsProcessingParameterFile,
    QgsProcessingParameterFileDestination,
    QgsProcessingParameterNumber,
    QgsProcessingUtils,
)
from qgis.PyQt.QtCore import QCoreApplication
from qgis.PyQt.QtGui import QIcon

from ..core.errors import Canceled, RoofReconError
from ..core.point_cloud import PointCloud
from ..core.io.point_cloud_io import read_point_cloud, write_point_cloud
from ..core.progress import Progress
from ..core.raster import Raster, read_raster, write_raster
from ..qgis_compat import FIELD_DOUBLE, FIELD_INT, FIELD_STRING, FILE_BEHAVIOR_FILE, PARAMETER_ADVANCED

PLUGIN_DIR = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))

# Parameter and output names shared by all algorithms so models and batch runs chain.
POINTS = "POINTS"
CRS = "CRS"
MASK = "MASK"
DTM = "DTM"
SEED = "SEED"
VIEWS = "VIEWS"
OUTPUT_POINTS = "OUTPUT_POINTS"
OUTPUT_DTM = "OUTPUT_DTM"
OUTPUT_MASK = "OUTPUT_MASK"
ROOFS = "ROOFS"
BUILDINGS = "BUILDINGS"
FOOTPRINTS = "FOOTPRINTS"
PRIMITIVES = "PRIMITIVES"
POINT_CLOUD_FILTER = "Point clouds (*.las *.laz *.ply *.xyz *.txt *.csv)"
LAS_FILTER = "LAZ files (*.laz);;LAS files (*.las)"


def tr(text: str) -> str:
    return QCoreApplication.translate("RoofRecon", text)


class RoofReconAlgorithm(QgsProcessingAlgorithm):
    """Base class: subclasses set NAME, DISPLAY_NAME, GROUP, GROUP_ID and HELP, and implement
    initAlgorithm and processAlgorithm. NAME and GROUP_ID never change once published."""

    NAME = ""
    DISPLAY_NAME = ""
    GROUP = ""
    GROUP_ID = ""
    HELP = ""

    def name(self):
        return self.NAME

    def displayName(self):
        return self.tr(self.DISPLAY_NAME)

    def group(self):
        return self.tr(self.GROUP)

    def groupId(self):
        return self.GROUP_ID

    def shortHelpString(self):
        return self.tr(self.HELP)

    def icon(self):
        return QIcon(os.path.join(PLUGIN_DIR, "icon.svg"))

    def tr(self, text):
        return QCoreApplication.translate("RoofRecon", text)

    def createInstance(self):
        return type(self)()


# ---- parameters -----------------------------------------------------------------------------

def add_points_parameter(alg, description: str = "Point cloud (LAS/LAZ/PLY/XYZ)", name: str = POINTS,
                         with_crs: bool = True, optional: bool = False):
    """A point cloud input: a file, or the name/id of a point cloud layer in the project."""
    alg.addParameter(QgsProcessingParameterFile(name, alg.tr(description), behavior=FILE_BEHAVIOR_FILE,
                                                fileFilter=POINT_CLOUD_FILTER, optional=optional))
    if with_crs:
        alg.addParameter(QgsProcessingParameterCrs(
            CRS, alg.tr("CRS of the points (only used when the file has none)"), optional=True))


def add_points_destination(alg, description: str = "Output point cloud", name: str = OUTPUT_POINTS,
                           optional: bool = False):
    alg.addParameter(QgsProcessingParameterFileDestination(name, alg.tr(description), LAS_FILTER,
                                                           optional=optional))


def add_views_parameter(alg):
    """Advanced: views per cluster of the roof shape network (core.roof_shape.segment_roof_shapes)."""
    param = QgsProcessingParameterNumber(
        VIEWS, alg.tr("Roof shape views per cluster (each turned about z; 4: more accurate, about 3x slower)"),
        QgsProcessingParameterNumber.Integer, 1, minValue=1, maxValue=8)
    param.setFlags(param.flags() | PARAMETER_ADVANCED)
    alg.addParameter(param)


def add_seed_parameter(alg, default: int = 0):
    alg.addParameter(QgsProcessingParameterNumber(SEED, alg.tr("Random seed"),
                                                  QgsProcessingParameterNumber.Integer, default, minValue=0))


# ---- conversions ----------------------------------------------------------------------------

def points_path(alg, parameters, context, name: str = POINTS) -> str:
    """The file behind a point cloud parameter: a path, or a project point cloud layer's source."""
    value = alg.parameterAsFile(parameters, name, context)
    if value and os.path.isfile(value):
        return value
    layer = None
    if value:
        layer = QgsProcessingUtils.mapLayerFromString(value, context)
    if layer is not None and layer.type() == QgsMapLayer.PointCloudLayer:
        source = layer.source().split("|")[0]
        if os.path.isfile(source):
            return source
    if not value:
        raise QgsProcessingException(alg.tr("No point cloud given"))
    raise QgsProcessingException(alg.tr("Point cloud file not found: {}").format(value))


def read_points(alg, parameters, context, name: str = POINTS, require_crs: bool = True) -> PointCloud:
    """Read a point cloud parameter through core, with the CRS parameter as a fallback CRS."""
    path = points_path(alg, parameters, context, name)
    crs_wkt = None
    if CRS in parameters and parameters.get(CRS) not in (None, ""):
        crs = alg.parameterAsCrs(parameters, CRS, context)
        if crs.isValid():
            crs_wkt = crs.toWkt()
    with core_errors():
        cloud = read_point_cloud(path, require_crs=False)
        if not cloud.crs_wkt:
            if crs_wkt is None and require_crs:
                raise RoofReconError(
                    f"Point cloud {path} has no CRS in its header; set the parameter "
                    f"'CRS of the points' to the coordinate reference system of the file")
            cloud.crs_wkt = crs_wkt
    return cloud


def read_raster_parameter(alg, parameters, context, name: str) -> Optional[Raster]:
    """A raster layer parameter read through core (None when the optional parameter is empty)."""
    layer = alg.parameterAsRasterLayer(parameters, name, context)
    if layer is None:
        return None
    with core_errors():
        return read_raster(layer.source())


def check_same_crs(alg, cloud: PointCloud, raster: Raster, what: str):
    """Refuse a raster whose CRS differs from the points' (reprojecting a mask blurs it)."""
    if not raster.crs_wkt or not cloud.crs_wkt:
        return
    a = QgsCoordinateReferenceSystem.fromWkt(cloud.crs_wkt)
    b = QgsCoordinateReferenceSystem.fromWkt(raster.crs_wkt)
    if a.isValid() and b.isValid() and a != b:
        raise QgsProcessingException(alg.tr(
            "The {} is in {} but the points are in {}; reproject it first "
            "(Raster > Projections > Warp)").format(what, b.userFriendlyIdentifier(), a.userFriendlyIdentifier()))


def write_points(cloud: PointCloud, path: str) -> str:
    with core_errors():
        return write_point_cloud(path, cloud)


def write_raster_output(raster: Raster, path: str) -> str:
    with core_errors():
        return write_raster(path, raster)


def qgis_crs(wkt: Optional[str]) -> QgsCoordinateReferenceSystem:
    return QgsCoordinateReferenceSystem.fromWkt(wkt) if wkt else QgsCoordinateReferenceSystem()


def cpu_threads() -> int:
    """The CPU threads QGIS allows its work (Options > Rendering > max cores; -1 = all of them)."""
    from qgis.core import QgsApplication

    n = QgsApplication.maxThreads()
    return n if n > 0 else (os.cpu_count() or 1)


def core_progress(feedback) -> Progress:
    """A core Progress that reports to and is canceled through a QgsProcessingFeedback."""
    if feedback is None:
        return Progress()
    return Progress(lambda f: feedback.setProgress(100.0 * f), feedback.isCanceled, feedback.pushInfo)


@contextmanager
def core_errors():
    """Turn core errors into the QgsProcessingException QGIS shows to the user."""
    try:
        yield
    except Canceled as exc:
        raise QgsProcessingException(tr("Canceled: no output was written")) from exc
    except RoofReconError as exc:
        raise QgsProcessingException(str(exc)) from exc
    except MemoryError as exc:
        raise QgsProcessingException(tr("Out of memory; process a smaller tile")) from exc


# ---- vector outputs ---------------------------------------------------------------------------

_FIELD_TYPES = {int: FIELD_INT, float: FIELD_DOUBLE, str: FIELD_STRING}


def make_fields(spec: Iterable[Tuple[str, type]]) -> QgsFields:
    """QgsFields from (name, python type) pairs."""
    fields = QgsFields()
    for field_name, kind in spec:
        fields.append(QgsField(field_name, _FIELD_TYPES[kind]))
    return fields


def write_features(alg, parameters, context, name: str, fields: QgsFields, wkb_type, crs,
                   rows: Iterable[Tuple[object, List[object]]]) -> str:
    """Create the sink `name` and add (QgsGeometry or None, attribute list) rows; returns its id."""
    sink, dest_id = alg.parameterAsSink(parameters, name, context, fields, wkb_type, crs)
    if sink is None:
        raise QgsProcessingException(alg.invalidSinkError(parameters, name))
    for geometry, attributes in rows:
        feature = QgsFeature(fields)
        if geometry is not None:
            feature.setGeometry(geometry)
        feature.setAttributes(list(attributes))
        sink.addFeature(feature, QgsFeatureSink.FastInsert)
    return dest_id
