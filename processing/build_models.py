"""Processing algorithm: Build 3D models (roof boundaries, roof topology, closed solids, exports)."""
from __future__ import annotations

from qgis.core import (
    QgsFeatureRequest,
    QgsGeometry,
    QgsProcessingParameterFeatureSink,
    QgsProcessingParameterFeatureSource,
    QgsProcessingParameterFileDestination,
    QgsProcessingParameterNumber,
    QgsProcessingParameterRasterLayer,
)

from . import common
from .layers import style_model_outputs
from ..qgis_compat import (SOURCE_VECTOR, SOURCE_VECTOR_POLYGON, WKB_POLYGON, WKB_POLYGONZ, WKB_SOLID,
                           solid_geometry)

ALPHA = "ALPHA"
OUTLINES = "OUTLINES"
CITYJSON = "CITYJSON"
OBJ = "OBJ"
ROOF_FIELDS = [("building_id", int), ("primitive_id", int), ("roof_shape", int), ("shape", str), ("kind", str),
               ("slope_deg", float), ("azimuth_deg", float), ("rmse_m", float), ("area_m2", float),
               ("n_points", int), ("params", str)]
BUILDING_FIELDS = [("building_id", int), ("lod", str), ("status", str), ("reason", str), ("ground_z_m", float),
                   ("roof_z_min", float), ("roof_z_median", float), ("roof_z_max", float), ("height_m", float),
                   ("roof_shapes", str), ("rmse_m", float), ("n_points", int)]
FOOTPRINT_FIELDS = [("building_id", int), ("status", str), ("area_m2", float)]


def _geometry(shape, from_wkt=QgsGeometry.fromWkt):
    return None if shape is None or shape.is_empty else from_wkt(shape.wkt)


def _plain(v):
    """A field value as plain Python (NULL QVariants become None)."""
    return None if v is None or (hasattr(v, "isNull") and v.isNull()) else v


def _value(v):
    return None if isinstance(v, float) and v != v else v


def add_model_outputs(alg):
    """The outputs of a 3D model run, the same in 'Build 3D models' and 'Reconstruct buildings'."""
    alg.addParameter(QgsProcessingParameterFeatureSink(common.ROOFS, alg.tr("Roof faces")))
    alg.addParameter(QgsProcessingParameterFeatureSink(common.BUILDINGS, alg.tr("Buildings (3D solids)")))
    alg.addParameter(QgsProcessingParameterFeatureSink(common.FOOTPRINTS, alg.tr("Footprints")))
    alg.addParameter(QgsProcessingParameterFileDestination(
        CITYJSON, alg.tr("CityJSON file"), "CityJSON (*.city.json *.json)", optional=True))
    alg.addParameter(QgsProcessingParameterFileDestination(
        OBJ, alg.tr("OBJ file"), "Wavefront OBJ (*.obj)", optional=True, createByDefault=False))


def _row(spec, values):
    """A feature's attribute list in its field order, from {field name: value}."""
    return [values[name] for name, _ in spec]


def _building_attributes(a):
    """A model's attributes plus its height above the ground (None when either height is unknown)."""
    known = a["roof_z_median"] is not None and a["ground_z_m"] is not None
    return dict(a, height_m=a["roof_z_median"] - a["ground_z_m"] if known else None)


class BuildModelsAlgorithm(common.RoofReconAlgorithm):
    NAME = "buildmodels"
    DISPLAY_NAME = "Build 3D models"
    GROUP = "Building models"
    GROUP_ID = "models"
    HELP = ("Turns fitted roof primitives into 3D building models. Each primitive's points get an "
            "alpha-shape outline; the building footprint (the outline of all its points, regularised to "
            "its main directions) is split among its primitives so that neighbouring roof faces share "
            "their edges, with ridges and valleys on the intersection lines of adjacent planes and step "
            "edges (vertical walls) where heights jump. Walls are draped down to the DTM and closed by a "
            "floor: one closed solid per building at LoD2.2, plus LoD1.2 (footprint extruded to the median "
            "roof height) and LoD1.3 (one block per roof level), which stand in when the roof fit fails. "
            "Every building gets a row in BUILDINGS with its status and the reason for a fallback. "
            "A hole in a footprint stays a courtyard only where the input shows points of no building "
            "in it (ground, a tree; cluster_id -1), as the whole labelled cloud does; a hole where "
            "nothing is seen is a void of the matching, and the roof goes on across it. "
            "OUTLINES (optional, e.g. cadastre footprints or the building mask as polygons) replace the "
            "outlines traced from the points; an outline without points gets a 'failed' row. "
            "PRIMITIVES is the layer written by 'Fit roof primitives'; without it, planes, cylinders and "
            "spheres are re-fitted by least squares to the points of each primitive_id.")

    def initAlgorithm(self, config=None):
        common.add_points_parameter(self, "Labelled points (with cluster_id and primitive_id)")
        self.addParameter(QgsProcessingParameterFeatureSource(
            common.PRIMITIVES, self.tr("Roof primitives"), [SOURCE_VECTOR], optional=True))
        self.addParameter(QgsProcessingParameterRasterLayer(common.DTM, self.tr("DTM")))
        self.addParameter(QgsProcessingParameterFeatureSource(
            OUTLINES, self.tr("Building outlines (optional: cadastre or mask polygons used as footprints)"),
            [SOURCE_VECTOR_POLYGON], optional=True))
        self.addParameter(QgsProcessingParameterNumber(
            ALPHA, self.tr("Alpha-shape radius (m, 0 = from the point spacing)"),
            QgsProcessingParameterNumber.Double, 0.0, minValue=0.0, maxValue=50.0))
        add_model_outputs(self)

    def process(self, parameters, context, feedback):
        from ..core.models.building_model import build_building_models
        from ..core.point_cloud import CLUSTER_ID, PRIMITIVE_ID

        cloud = common.read_points(self, parameters, context, feedback=feedback)
        if CLUSTER_ID not in cloud.extra or PRIMITIVE_ID not in cloud.extra:
            raise common.QgsProcessingException(self.tr(
                "The points have no cluster_id and primitive_id: run 'Extract building points' and "
                "'Fit roof primitives' first"))
        dtm = common.read_raster_parameter(self, parameters, context, common.DTM)
        common.check_raster(self, cloud, dtm, self.tr("DTM"), feedback)
        primitives = self.primitives(parameters, context, cloud, feedback)
        alpha = self.parameterAsDouble(parameters, ALPHA, context) or None
        footprints = self.outlines(parameters, context, cloud)
        with common.core_errors():
            faces, models = build_building_models(
                cloud.xyz, cloud.dimension(CLUSTER_ID), cloud.dimension(PRIMITIVE_ID), primitives, dtm,
                footprints=footprints, alpha_m=alpha, progress=common.core_progress(feedback).part(0.0, 0.9))
        results = write_model_outputs(self, parameters, context, feedback, faces, models,
                                      primitive_params(primitives), cloud.crs_wkt)
        style_model_outputs(context, results)
        return results

    def outlines(self, parameters, context, cloud):
        """{building id: footprint} from the OUTLINES layer (in the points' CRS), or None."""
        from shapely import wkb

        from qgis.core import QgsCoordinateTransform

        from ..core.models.building_model import outlines_by_building
        from ..core.point_cloud import CLUSTER_ID

        source = self.parameterAsSource(parameters, OUTLINES, context) if parameters.get(OUTLINES) else None
        if source is None:
            return None
        crs = common.qgis_crs(cloud.crs_wkt)
        transform = None
        if crs.isValid() and source.sourceCrs().isValid() and source.sourceCrs() != crs:
            transform = QgsCoordinateTransform(source.sourceCrs(), crs, context.transformContext())
        polygons = []
        for feature in source.getFeatures(QgsFeatureRequest()):
            geometry = QgsGeometry(feature.geometry())
            if geometry.isEmpty():
                continue
            if transform is not None:
                geometry.transform(transform)
            shape = wkb.loads(bytes(geometry.asWkb()))
            polygons.extend(getattr(shape, "geoms", [shape]))
        return outlines_by_building(cloud.xyz[:, :2], cloud.dimension(CLUSTER_ID), polygons)

    def primitives(self, parameters, context, cloud, feedback):
        """Primitives from the PRIMITIVES layer, refitted to the points where none is given."""
        from ..core.point_cloud import CLUSTER_ID, PRIMITIVE_ID, ROOF_SHAPE
        from ..core.primitives.records import primitive_from_record, refit_primitives

        found = {}
        source = self.parameterAsSource(parameters, common.PRIMITIVES, context) \
            if parameters.get(common.PRIMITIVES) else None
        if source is not None:
            names = source.fields().names()
            for feature in source.getFeatures(QgsFeatureRequest()):
                p = primitive_from_record({n: _plain(v) for n, v in zip(names, feature.attributes())})
                if p is not None:
                    found[p.primitive_id] = p
        pid = cloud.dimension(PRIMITIVE_ID)
        refit = refit_primitives(cloud.xyz, cloud.dimension(CLUSTER_ID), pid, cloud.dimension(ROOF_SHAPE))
        missing = [p for p in refit if p.primitive_id not in found]
        if missing and found:
            feedback.pushInfo(self.tr("{} primitives not in the layer were re-fitted to their points").format(
                len(missing)))
        for p in missing:
            found[p.primitive_id] = p
        return list(found.values())


def primitive_params(primitives) -> dict:
    """{primitive id: its parameters as the JSON text of the ROOFS layer's `params` field}."""
    from ..core.primitives.records import primitive_record

    return {p.primitive_id: primitive_record(p)["params"] for p in primitives}


def write_model_outputs(alg, parameters, context, feedback, faces, models, params, crs_wkt) -> dict:
    """ROOFS, BUILDINGS, FOOTPRINTS sinks and the CityJSON / OBJ files of built models (shared with
    'Reconstruct buildings' and 'Reconstruct tiles'); `params`: primitive_params of the faces'
    primitives. Returns {output name: destination}."""
    from ..core.io.model_export import model_attributes, solid_multipolygon, write_cityjson, write_obj
    from ..core.point_cloud import ROOF_SHAPES

    crs = common.qgis_crs(crs_wkt)
    roof_rows = [(_geometry(f.polygon), _row(ROOF_FIELDS, {
        "building_id": f.building_id, "primitive_id": f.primitive_id, "roof_shape": f.roof_shape,
        "shape": ROOF_SHAPES[f.roof_shape] if 0 <= f.roof_shape < len(ROOF_SHAPES) else "", "kind": f.kind,
        "slope_deg": f.slope_deg, "azimuth_deg": f.azimuth_deg, "rmse_m": _value(f.rmse_m),
        "area_m2": f.area_m2, "n_points": f.n_points,
        "params": params[f.primitive_id]})) for f in faces]
    building_rows = [(_geometry(solid_multipolygon(m), solid_geometry) if m.lod else None,
                      _row(BUILDING_FIELDS, _building_attributes(model_attributes(m)))) for m in models]
    footprint_rows = [(_geometry(m.footprint), _row(FOOTPRINT_FIELDS, {
        "building_id": m.building_id, "status": m.status, "area_m2": float(m.footprint.area)})) for m in models]
    results = {}
    for name, spec, wkb, rows in ((common.ROOFS, ROOF_FIELDS, WKB_POLYGONZ, roof_rows),
                                  (common.BUILDINGS, BUILDING_FIELDS, WKB_SOLID, building_rows),
                                  (common.FOOTPRINTS, FOOTPRINT_FIELDS, WKB_POLYGON, footprint_rows)):
        results[name] = common.write_features(alg, parameters, context, name, common.make_fields(spec),
                                              wkb, crs, rows)
    for name, writer in ((CITYJSON, lambda p: write_cityjson(p, models, crs_wkt)),
                         (OBJ, lambda p: write_obj(p, models))):
        path = alg.parameterAsFileOutput(parameters, name, context)
        if path:
            with common.core_errors():
                writer(alg.outputs.stage(path))   # moved into place with the others, or not at all
            results[name] = path
    counts = {s: sum(m.status == s for m in models) for s in ("ok", "fallback", "failed")}
    feedback.pushInfo(alg.tr("{} buildings: {} LoD2.2, {} fallback, {} failed; {} roof faces").format(
        len(models), counts["ok"], counts["fallback"], counts["failed"], len(faces)))
    for m in models:
        if m.status != "ok":
            feedback.pushInfo(alg.tr("building {}: {} ({})").format(m.building_id, m.status, m.reason))
    return results


ALGORITHMS = [BuildModelsAlgorithm]
