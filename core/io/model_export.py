"""Building models for users outside QGIS: CityJSON 2.0 (LoD 1.2/1.3/2.2 with semantic surfaces)
and Wavefront OBJ, plus the 3D multipolygon a GeoPackage layer stores per building."""
from __future__ import annotations

import json
import math
from typing import Dict, Optional, Sequence

import numpy as np
from shapely.geometry import MultiPolygon, Polygon

from ..models.building_model import BuildingModel, model_triangles
from ..models.building_solid import GROUND, ROOF, WALL
from .files import atomic_output
from ..point_cloud import ROOF_SHAPES

LODS = ("1.2", "1.3", "2.2")
SCALE_M = 0.001


def epsg_of(crs_wkt: Optional[str]) -> Optional[int]:
    """EPSG code of a CRS given as WKT, when it has one."""
    if not crs_wkt:
        return None
    try:
        from rasterio.crs import CRS
        return CRS.from_wkt(crs_wkt).to_epsg()
    except Exception:  # unknown or custom CRS: CityJSON then has no referenceSystem
        return None


def _number(value) -> Optional[float]:
    v = float(value)
    return v if math.isfinite(v) else None


def model_attributes(model: BuildingModel) -> Dict[str, object]:
    """The model's attributes as plain JSON values (None for unknown numbers)."""
    return {
        "building_id": int(model.building_id), "status": model.status, "reason": model.reason,
        "lod": model.lod, "ground_z_m": _number(model.ground_z_m), "roof_z_min": _number(model.roof_z_min),
        "roof_z_median": _number(model.roof_z_median), "roof_z_max": _number(model.roof_z_max),
        "roof_shapes": ",".join(ROOF_SHAPES[s] for s in model.roof_shapes if 0 <= s < len(ROOF_SHAPES)),
        "rmse_m": _number(model.rmse_m), "n_points": int(model.n_points),
    }


def cityjson_document(models: Sequence[BuildingModel], crs_wkt: Optional[str] = None) -> dict:
    """A CityJSON 2.0 document: one Building per model, one Solid per available LoD."""
    rings = [r for m in models for lod in LODS for s in m.surfaces.get(lod, []) for r in [s.ring] + list(s.holes)]
    translate = np.floor(np.concatenate(rings).min(axis=0)) if rings else np.zeros(3)
    allq = np.round((np.concatenate(rings) - translate) / SCALE_M).astype(np.int64) if rings else np.zeros((0, 3), np.int64)
    vertices, index = np.unique(allq, axis=0, return_inverse=True)
    index = index.reshape(-1)
    cursor = 0
    objects = {}
    for m in models:
        geometry = []
        for lod in LODS:
            shell, values, types = [], [], []
            for s in m.surfaces.get(lod, []):
                surface = []
                for r in [s.ring] + list(s.holes):
                    ids = index[cursor:cursor + len(r)]
                    cursor += len(r)
                    ids = ids[ids != np.roll(ids, 1)] if len(ids) > 1 else ids
                    if len(np.unique(ids)) >= 3:
                        surface.append([int(i) for i in ids])
                if surface:
                    if s.semantic not in types:
                        types.append(s.semantic)
                    shell.append(surface)
                    values.append(types.index(s.semantic))
            if len(shell) >= 4:
                geometry.append({"type": "Solid", "lod": lod, "boundaries": [shell],
                                 "semantics": {"surfaces": [{"type": t} for t in types], "values": [values]}})
        objects[f"building_{m.building_id}"] = {"type": "Building", "attributes": model_attributes(m),
                                                "geometry": geometry}
    doc = {"type": "CityJSON", "version": "2.0",
           "transform": {"scale": [SCALE_M] * 3, "translate": [float(t) for t in translate]},
           "metadata": {"title": "RoofRecon building models"},
           "CityObjects": objects, "vertices": vertices.tolist()}
    epsg = epsg_of(crs_wkt)
    if epsg:
        doc["metadata"]["referenceSystem"] = f"https://www.opengis.net/def/crs/EPSG/0/{epsg}"
    if len(vertices):
        lo = vertices.min(axis=0) * SCALE_M + translate
        hi = vertices.max(axis=0) * SCALE_M + translate
        doc["metadata"]["geographicalExtent"] = [float(v) for v in np.concatenate([lo, hi])]
    return doc


def write_cityjson(path: str, models: Sequence[BuildingModel], crs_wkt: Optional[str] = None) -> str:
    """Write the models as CityJSON 2.0 (atomically)."""
    doc = cityjson_document(models, crs_wkt)
    with atomic_output(path) as tmp:
        with open(tmp, "w", encoding="utf-8") as f:
            json.dump(doc, f, separators=(",", ":"))
    return path


def write_obj(path: str, models: Sequence[BuildingModel]) -> str:
    """Write the models' best LoD as triangles in a Wavefront OBJ, one group per building."""
    with atomic_output(path) as tmp:
        with open(tmp, "w", encoding="utf-8") as f:
            f.write("# RoofRecon building models (map coordinates, metres)\n")
            offset = 1
            for m in models:
                tri = model_triangles(m)
                if len(tri) == 0:
                    continue
                verts, inv = np.unique(np.round(tri.reshape(-1, 3), 4), axis=0, return_inverse=True)
                faces = inv.reshape(-1, 3) + offset
                f.write(f"g building_{m.building_id}\n")
                f.write("".join(f"v {x:.3f} {y:.3f} {z:.3f}\n" for x, y, z in verts))
                f.write("".join(f"f {a} {b} {c}\n" for a, b, c in faces))
                offset += len(verts)
    return path


def solid_multipolygon(model: BuildingModel, lod: Optional[str] = None) -> MultiPolygon:
    """The solid's surfaces as one 3D MultiPolygon (what the GeoPackage `buildings` layer stores)."""
    surfaces = model.surfaces.get(lod or model.lod, [])
    return MultiPolygon([Polygon(s.ring, list(s.holes)) for s in surfaces])


__all__ = ["write_cityjson", "write_obj", "cityjson_document", "solid_multipolygon",
           "model_attributes", "epsg_of", "ROOF", "WALL", "GROUND"]
