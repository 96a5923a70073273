"""What every RoofRecon algorithm shares: the base class, parameter conversions, core error handling.

Algorithms stay thin: declare parameters, convert them here, call core, write outputs here.
"""
from __future__ import annotations

import os
import re
from contextlib import contextmanager
from typing import Iterable, List, Optional, Tuple

import numpy as np
from qgis.core import (
    Qgis,
    QgsCoordinateReferenceSystem,
    QgsFeature,
    QgsFeatureSink,
    QgsField,
    QgsFields,
    QgsMapLayer,
    QgsProcessingAlgorithm,
    QgsProcessingException,
    QgsProcessingParameterCrs,
    QgsProcessingParameterFeatureSink,
    QgsProcessingParameterFile,
    QgsProcessingParameterFileDestination,
    QgsProcessingParameterNumber,
    QgsProcessingParameterPointCloudLayer,
    QgsProcessingParameterRasterDestination,
    QgsProcessingParameterVectorDestination,
    QgsProcessingUtils,
    QgsProperty,
    QgsUnitTypes,
)
from qgis.PyQt.QtCore import QCoreApplication
from qgis.PyQt.QtGui import QIcon

from ..core.dependencies import BASE_IMPORTS, dependency_problem
from ..core.errors import Canceled, RoofReconError
from ..core.point_cloud import PointCloud
from ..core.io.files import OutputSet, output_folder_problem
from ..core.io.point_cloud_io import check_tile_span, drop_outlying_points, read_point_cloud, write_point_cloud
from ..core.progress import Progress
from ..core.raster import Raster, read_raster, write_raster
from ..qgis_compat import (FIELD_DOUBLE, FIELD_INT, FIELD_STRING, FILE_BEHAVIOR_FILE, PARAMETER_ADVANCED, _enum,
                           can_open_point_cloud_files)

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
RASTER_EXTENSIONS = ("tif", "tiff")  # core.raster.write_raster writes GeoTIFF whatever the name says
# Below this share of the points on a DTM or mask, the run goes on with a warning (none: refused).
MIN_RASTER_COVER_SHARE = 0.5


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

    # Import names this algorithm needs beyond BASE_IMPORTS (e.g. "CSF", "torch").
    REQUIRES: Tuple[str, ...] = ()

    def checkParameterValues(self, parameters, context):  # noqa: N802 (QGIS API)
        """The points, QGIS's checks, then the packages, every output path and the algorithm's own checks,
        before any work: a bad last output must not cost a run."""
        problem = points_problem(self, parameters, context)  # before QGIS's "Incorrect parameter value"
        if problem:
            return False, problem
        ok, message = super().checkParameterValues(parameters, context)
        if not ok:
            return ok, message
        message = (dependency_problem(BASE_IMPORTS + self.REQUIRES) or output_problem(self, parameters, context)
                   or self.check_inputs(parameters, context))
        return (False, message) if message else (True, "")

    def check_inputs(self, parameters, context) -> Optional[str]:
        """A subclass's up-front check of its inputs (e.g. a model file): a message, or None."""
        return None

    def processAlgorithm(self, parameters, context, feedback):  # noqa: N802 (QGIS API)
        """process() with all or nothing: its outputs are moved into place only when it succeeds, and a
        failure or cancel removes what it wrote."""
        self.outputs = OutputSet()
        try:
            with core_errors():  # also a cancel or core error raised between the algorithm's core calls
                results = self.process(parameters, context, feedback)
            if feedback is not None and feedback.isCanceled():
                raise QgsProcessingException(tr("Canceled: no output was written"))
            self.outputs.commit()
        except OSError as exc:
            self._discard_outputs(feedback)
            raise QgsProcessingException(os_error_message(exc)) from exc
        except BaseException:
            self._discard_outputs(feedback)
            raise
        return results

    def _discard_outputs(self, feedback):
        started = self.outputs.discard()
        if started and feedback is not None:
            feedback.pushInfo(tr("Unfinished outputs removed: {}").format(", ".join(started)))

    def process(self, parameters, context, feedback) -> dict:
        raise NotImplementedError


# ---- parameters -----------------------------------------------------------------------------

_STATIC_PROPERTY = _enum(Qgis, "PropertyType", "Static", QgsProperty, "StaticProperty")


class PointCloudLayerOrFile(QgsProcessingParameterPointCloudLayer):
    """A point cloud layer parameter (the project's point cloud layers in a list, and a browse button)
    that also takes a point cloud file the build cannot open as a layer: core reads files with laspy, so
    a plain LAZ is fine on a QGIS with COPC but no PDAL, where QGIS's own check would refuse it."""

    def checkValueIsAcceptable(self, value, context=None):  # noqa: N802 (QGIS API)
        if isinstance(value, QgsProperty) and value.propertyType() == _STATIC_PROPERTY:
            value = value.staticValue()
        if isinstance(value, str) and value:  # a path or a layer's id or name: points_path judges it, clearly
            return True
        return super().checkValueIsAcceptable(value, context)

    def createFileFilter(self):  # noqa: N802 (QGIS API): browse to the files core reads, too
        return POINT_CLOUD_FILTER + ";;" + super().createFileFilter()

    def clone(self):
        copy = PointCloudLayerOrFile(self.name(), self.description(), self.defaultValue())
        copy.setFlags(self.flags())
        copy.setHelp(self.help())
        copy.setMetadata(self.metadata())
        return copy


def add_points_parameter(alg, description: str = "Point cloud (LAS/LAZ/PLY/XYZ)", name: str = POINTS,
                         with_crs: bool = True, optional: bool = False):
    """A point cloud input: a point cloud layer where the build can open point cloud files as layers (PDAL
    or COPC), else a file (Debian 12's 3.22). Either way it takes a file path or a layer's id or name, under
    the same name, so models, batch runs and qgis_process calls work on every build."""
    if can_open_point_cloud_files():
        param = PointCloudLayerOrFile(name, alg.tr(description), optional=optional)
    else:
        param = QgsProcessingParameterFile(name, alg.tr(description), behavior=FILE_BEHAVIOR_FILE,
                                           fileFilter=POINT_CLOUD_FILTER, optional=optional)
    alg.addParameter(param)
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
    """The file behind a point cloud parameter: a path, a point cloud layer, or a project layer's id or
    name. The file is read with laspy whatever QGIS provider opened the layer (pdal, copc)."""
    value = parameters.get(name)
    if isinstance(value, QgsMapLayer):
        layer = value
    else:
        text = alg.parameterAsString(parameters, name, context)  # also a model's property, evaluated
        if not text:
            raise QgsProcessingException(alg.tr("No point cloud given"))
        if os.path.isfile(text):
            return point_cloud_file(alg, text)
        # a layer of the project by id or name; a path QGIS cannot open stays a path (no new layer loaded)
        layer = QgsProcessingUtils.mapLayerFromString(text, context, False)
        if layer is None:
            return point_cloud_file(alg, text)
    if layer.type() != QgsMapLayer.PointCloudLayer:
        raise QgsProcessingException(alg.tr("Layer '{}' is not a point cloud layer").format(layer.name()))
    return point_cloud_file(alg, layer.source(), layer.name())


def points_problem(alg, parameters, context) -> Optional[str]:
    """Why the POINTS given cannot be read (no such file or layer, EPT, .vpc), before any work."""
    if alg.parameterDefinition(POINTS) is None or parameters.get(POINTS) in (None, ""):
        return None
    try:
        points_path(alg, parameters, context)
    except QgsProcessingException as exc:
        return f"{POINTS}: {exc}"
    return None


def point_cloud_file(alg, source: str, layer_name: str = "") -> str:
    """A point cloud source as a local file laspy reads, or why not (EPT, a virtual point cloud, a URL)."""
    source = source.split("|")[0]
    what = alg.tr("Layer '{}' ({})").format(layer_name, source) if layer_name else source
    lower = source.lower()
    if lower.endswith(".vpc"):
        raise QgsProcessingException(alg.tr(
            "{} is a virtual point cloud (.vpc) of many tiles: run 'Reconstruct tiles' "
            "(roofrecon:reconstructtiles) on it, or give one of its tiles").format(what))
    if lower.endswith("ept.json"):
        raise QgsProcessingException(alg.tr(
            "{} is an Entwine (EPT) point cloud, a folder of tiles that cannot be read as one file: give the "
            "LAS/LAZ/COPC file it was made from, or export the layer to LAZ first").format(what))
    if "://" in source:
        raise QgsProcessingException(alg.tr(
            "{} is not a local file: RoofRecon reads point clouds from files on this computer; "
            "download it first").format(what))
    if not os.path.isfile(source):
        raise QgsProcessingException(alg.tr("Point cloud file not found: {}").format(what))
    return source


def read_points(alg, parameters, context, name: str = POINTS, require_crs: bool = True,
                feedback=None) -> PointCloud:
    """Read a point cloud parameter through core, with the CRS parameter as a fallback CRS; refuse a CRS
    not in metres and drop stray points far from the rest (logged with their count)."""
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
        check_metric_crs(cloud.crs_wkt, f"Point cloud {os.path.basename(path)}")
        cloud, dropped = drop_outlying_points(cloud, f"Point cloud {path}")
        check_tile_span(cloud, f"Point cloud {path}")
    if dropped and feedback is not None:
        feedback.pushWarning(tr("{} stray points far from the rest of {} dropped (e.g. at 0, 0)").format(
            dropped, os.path.basename(path)))
    return cloud


_METRES = QgsUnitTypes.encodeUnit(_enum(Qgis, "DistanceUnit", "Meters", QgsUnitTypes, "DistanceMeters"))


def check_metric_crs(crs_wkt: Optional[str], what: str) -> None:
    """Refuse a geographic CRS (degrees) or a projected one in other units than metres (US feet)."""
    crs = qgis_crs(crs_wkt)
    if not crs.isValid():
        return
    if crs.isGeographic():
        raise RoofReconError(f"{what} is in {crs.userFriendlyIdentifier()}, a geographic CRS in degrees; "
                             f"reproject it to a projected CRS in metres (e.g. its UTM zone) first")
    units = crs.mapUnits()
    if QgsUnitTypes.encodeUnit(units) != _METRES:
        raise RoofReconError(f"{what} is in {crs.userFriendlyIdentifier()}, whose unit is "
                             f"{QgsUnitTypes.toString(units)}, not metres; reproject it to a CRS in metres first")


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


def _extent(bounds) -> str:
    return "({:.1f}, {:.1f}) to ({:.1f}, {:.1f})".format(*bounds)


def check_raster(alg, cloud: PointCloud, raster: Raster, what: str, feedback=None):
    """Refuse a DTM or mask in another CRS or whose extent misses the points (both extents in the message);
    warn when it covers less than MIN_RASTER_COVER_SHARE of them."""
    check_same_crs(alg, cloud, raster, what)
    xmin, ymin, xmax, ymax = raster.bounds
    x, y = cloud.xyz[:, 0], cloud.xyz[:, 1]
    on = np.count_nonzero((x >= xmin) & (x <= xmax) & (y >= ymin) & (y <= ymax))
    points_extent = _extent((x.min(), y.min(), x.max(), y.max()))
    if on == 0:
        raise QgsProcessingException(alg.tr(
            "The {} covers {} but the points lie in {}: none of them is on it; give the {} of these points"
        ).format(what, _extent(raster.bounds), points_extent, what))
    if on < MIN_RASTER_COVER_SHARE * len(cloud) and feedback is not None:
        feedback.pushWarning(alg.tr("The {} ({}) covers only {} of the {} points ({})").format(
            what, _extent(raster.bounds), on, len(cloud), points_extent))


def check_mask_selects(alg, cloud: PointCloud, mask: Raster):
    """Refuse a building mask that selects no point (all zero, or its buildings are elsewhere)."""
    selected, _ = mask.set_at(cloud.xyz[:, :2])
    if not selected.any():
        raise QgsProcessingException(alg.tr(
            "No building points: the mask selects 0 of {} points (no cell > 0 under them); give the "
            "building mask of these points, or leave the mask empty to derive one from the points"
        ).format(len(cloud)))


# ---- outputs: checked before any work, written all or nothing ------------------------------

_PROVIDER_URI = re.compile(r"^(memory|ogr|postgres|postgis|spatialite|TEMPORARY_OUTPUT)\b|://", re.IGNORECASE)


def _allowed_extensions(definition) -> Tuple[str, ...]:
    if isinstance(definition, QgsProcessingParameterFileDestination):
        return tuple(e.lower() for e in re.findall(r"\*\.([\w.]+)", definition.fileFilter()))
    if isinstance(definition, QgsProcessingParameterRasterDestination):
        return RASTER_EXTENSIONS
    if isinstance(definition, (QgsProcessingParameterFeatureSink, QgsProcessingParameterVectorDestination)):
        return tuple(e.lower() for e in definition.supportedOutputVectorLayerExtensions())
    return ()


def _destination(alg, parameters, context, definition) -> str:
    """The file an output parameter names ('' for none, a memory layer or a database)."""
    if not parameters.get(definition.name()):
        return ""
    if isinstance(definition, QgsProcessingParameterFileDestination):
        value = alg.parameterAsFileOutput(parameters, definition.name(), context)
    else:
        value = alg.parameterAsOutputLayer(parameters, definition.name(), context)
    value = (value or "").split("|")[0]
    return "" if _PROVIDER_URI.search(value) else value


def output_problem(alg, parameters, context) -> Optional[str]:
    """Why an output path of the algorithm cannot be written (extension, folder), naming the parameter."""
    for definition in alg.destinationParameterDefinitions():
        allowed = _allowed_extensions(definition)
        path = _destination(alg, parameters, context, definition) if allowed else ""
        if not path:
            continue
        name = os.path.basename(path).lower()
        if not any(name.endswith("." + ext) and len(name) > len(ext) + 1 for ext in allowed):
            return alg.tr("{} ({}): {} is not an allowed file type; use one of {}").format(
                definition.name(), definition.description(), path, ", ".join("." + e for e in allowed))
        problem = output_folder_problem(path)
        if problem:
            return alg.tr("{} ({}): {}").format(definition.name(), definition.description(), problem)
    return None


def os_error_message(exc: OSError) -> str:
    """An OSError as the user needs it: what could not be written or read, and the folder."""
    path = exc.filename or ""
    folder = os.path.dirname(os.path.abspath(path)) if path else ""
    where = tr(" in the folder {}").format(folder) if folder else ""
    return tr("Cannot write {}{}: {}; no output was written").format(
        os.path.basename(path) or tr("an output"), where, exc.strerror or exc)


def write_points(cloud: PointCloud, path: str, outputs: Optional[OutputSet] = None) -> str:
    """Write a point cloud output; with `outputs`, under a hidden name until the run commits."""
    with core_errors():
        write_point_cloud(outputs.stage(path) if outputs is not None else path, cloud)
    return path


def write_raster_output(raster: Raster, path: str, outputs: Optional[OutputSet] = None) -> str:
    with core_errors():
        write_raster(outputs.stage(path) if outputs is not None else path, raster)
    return path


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
    outputs = getattr(alg, "outputs", None)
    value = alg.parameterAsOutputLayer(parameters, name, context) if parameters.get(name) else ""
    # A file QGIS creates whole in place: removed, and an old one put back, if the run fails. Not a layer
    # added to a GeoPackage (|layername=), a database, nor a shapefile's set of files.
    if (outputs is not None and value and "|" not in value and not _PROVIDER_URI.search(value)
            and not value.lower().endswith(".shp")):
        outputs.created_in_place(value)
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
