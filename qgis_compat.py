"""Names that moved between QGIS 3.22 and 4.x, kept in one place.

QGIS 3.30+ moved many enums into Qgis.*; Qt6 builds drop the unscoped Qt
names. Everything version-dependent the plugin needs is looked up here.
"""
from __future__ import annotations

from qgis.core import Qgis, QgsProcessing, QgsProcessingParameterDefinition, QgsProcessingParameterFile, QgsWkbTypes

QGIS_VERSION_INT = Qgis.QGIS_VERSION_INT if hasattr(Qgis, "QGIS_VERSION_INT") else Qgis.versionInt()


def _enum(scoped_owner, scoped_name, member, legacy_owner, legacy_name):
    """Qgis.<scoped_name>.<member> where it exists (3.30+), else legacy_owner.<legacy_name>."""
    scoped = getattr(scoped_owner, scoped_name, None)
    if scoped is not None and hasattr(scoped, member):
        return getattr(scoped, member)
    return getattr(legacy_owner, legacy_name)


FILE_BEHAVIOR_FILE = _enum(Qgis, "ProcessingFileParameterBehavior", "File",
                           QgsProcessingParameterFile, "File")
FILE_BEHAVIOR_FOLDER = _enum(Qgis, "ProcessingFileParameterBehavior", "Folder",
                             QgsProcessingParameterFile, "Folder")
PARAMETER_ADVANCED = _enum(Qgis, "ProcessingParameterFlag", "Advanced",
                           QgsProcessingParameterDefinition, "FlagAdvanced")
SOURCE_VECTOR_ANY = _enum(Qgis, "ProcessingSourceType", "VectorAnyGeometry",
                          QgsProcessing, "TypeVectorAnyGeometry")
SOURCE_VECTOR_POLYGON = _enum(Qgis, "ProcessingSourceType", "VectorPolygon",
                              QgsProcessing, "TypeVectorPolygon")
SOURCE_VECTOR = _enum(Qgis, "ProcessingSourceType", "Vector", QgsProcessing, "TypeVector")
SOURCE_RASTER = _enum(Qgis, "ProcessingSourceType", "Raster", QgsProcessing, "TypeRaster")

WKB_POLYGON = _enum(Qgis, "WkbType", "Polygon", QgsWkbTypes, "Polygon")
WKB_POLYGONZ = _enum(Qgis, "WkbType", "PolygonZ", QgsWkbTypes, "PolygonZ")
WKB_MULTIPOLYGONZ = _enum(Qgis, "WkbType", "MultiPolygonZ", QgsWkbTypes, "MultiPolygonZ")
WKB_POINTZ = _enum(Qgis, "WkbType", "PointZ", QgsWkbTypes, "PointZ")
WKB_NOGEOMETRY = _enum(Qgis, "WkbType", "NoGeometry", QgsWkbTypes, "NoGeometry")

try:  # 3.38+: QgsField takes QMetaType.Type; older: QVariant.Type
    from qgis.PyQt.QtCore import QMetaType
    _mt = QMetaType.Type if hasattr(QMetaType, "Type") else QMetaType
    FIELD_INT, FIELD_DOUBLE, FIELD_STRING = _mt.Int, _mt.Double, _mt.QString
    if QGIS_VERSION_INT < 33800:
        raise ImportError
except (ImportError, AttributeError):
    from qgis.PyQt.QtCore import QVariant
    FIELD_INT, FIELD_DOUBLE, FIELD_STRING = QVariant.Int, QVariant.Double, QVariant.String

try:
    from qgis.core import QgsPolyhedralSurface  # noqa: F401 (3.40+)
    HAS_POLYHEDRAL_SURFACE = True
except ImportError:
    HAS_POLYHEDRAL_SURFACE = False

# A closed building solid: a PolyhedralSurfaceZ where QGIS has the type (3.40+), its faces as a
# MultiPolygonZ before. Both list the same polygons, so only the WKT tag differs.
WKB_SOLID = (_enum(Qgis, "WkbType", "PolyhedralSurfaceZ", QgsWkbTypes, "PolyhedralSurfaceZ")
             if HAS_POLYHEDRAL_SURFACE else WKB_MULTIPOLYGONZ)


def solid_geometry(faces_wkt: str):
    """The QgsGeometry of type WKB_SOLID for a solid's faces given as MultiPolygon Z WKT."""
    from qgis.core import QgsGeometry

    if HAS_POLYHEDRAL_SURFACE:
        tag, _, rings = faces_wkt.partition("(")
        if tag.strip().upper().startswith("MULTIPOLYGON"):
            faces_wkt = "POLYHEDRALSURFACE Z (" + rings
    return QgsGeometry.fromWkt(faces_wkt)


def solid_patches(shape) -> list:
    """The polygons of a polygon, multi-polygon or polyhedral surface (an abstract geometry)."""
    if HAS_POLYHEDRAL_SURFACE and QgsWkbTypes.flatType(shape.wkbType()) == _enum(
            Qgis, "WkbType", "PolyhedralSurface", QgsWkbTypes, "PolyhedralSurface"):
        # PyQGIS 3.40 hands polyhedral surfaces out as bare QgsAbstractGeometry: rebuild the type.
        surface = QgsPolyhedralSurface()
        surface.fromWkt(shape.asWkt())
        return [surface.patchN(i).clone() for i in range(surface.numPatches())]  # patches die with it
    if hasattr(shape, "numGeometries"):
        return [p for i in range(shape.numGeometries()) for p in solid_patches(shape.geometryN(i))]
    return [shape] if hasattr(shape, "exteriorRing") else []


def point_cloud_layer_type():
    """The Processing source type for point cloud layers, or None before it existed."""
    scoped = getattr(Qgis, "ProcessingSourceType", None)
    if scoped is not None and hasattr(scoped, "PointCloud"):
        return scoped.PointCloud
    return getattr(QgsProcessing, "TypePointCloud", None)


def _has_provider(key: str) -> bool:
    from qgis.core import QgsProviderRegistry
    return key in QgsProviderRegistry.instance().providerList()


def has_las_provider() -> bool:
    """True where QGIS can open LAS/LAZ as a point cloud layer (pdal provider, 3.18+ builds with PDAL)."""
    return _has_provider("pdal")


def has_copc_provider() -> bool:
    """True where QGIS opens .copc.laz natively (copc provider, 3.26+, also in builds without PDAL)."""
    return _has_provider("copc")


def can_open_point_cloud_files() -> bool:
    """True where a point cloud file can be a layer: LAS/LAZ (pdal) or COPC. Debian 12's 3.22 has neither
    (only 'ept', whose folders no user picks as a file)."""
    return has_las_provider() or has_copc_provider()


def altitude_clamping_absolute():
    """Absolute altitude clamping for 3D symbols: Qgis.AltitudeClamping (3.26+) or Qgs3DTypes (3.22)."""
    scoped = getattr(Qgis, "AltitudeClamping", None)
    if scoped is not None:
        return scoped.Absolute
    from qgis._3d import Qgs3DTypes
    return Qgs3DTypes.AltClampAbsolute


def model_output_name(model, child_id: str, output_name: str) -> str:
    """A model output's parameter/result name: 'child:output' up to QGIS 3.2x, the output's own name later."""
    names = {p.name() for p in model.destinationParameterDefinitions()}
    prefixed = f"{child_id}:{output_name}"
    return prefixed if prefixed in names else output_name
