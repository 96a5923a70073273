"""Building models and roof faces as plain JSON and back: what a finished tile keeps on disk so that a
re-run after a crash or a cancel does only the rest, and what Dask workers hand back.

JSON, not pickle: a results folder may be shared, and reading it must never run code.
"""
from __future__ import annotations

import json
import math
from typing import Dict, List, Tuple

import numpy as np
from shapely import wkt as shapely_wkt

from ..errors import RoofReconError
from ..models.building_model import BuildingModel, RoofFace
from ..models.building_solid import Surface
from .files import atomic_output

FORMAT = "roofrecon-tile-models"
FORMAT_VERSION = 1


def _number(v) -> object:
    return None if v is None or (isinstance(v, float) and math.isnan(v)) else float(v)


def _float(v) -> float:
    return float("nan") if v is None else float(v)


def _surface_record(s: Surface) -> dict:
    return {"semantic": s.semantic, "ring": np.asarray(s.ring, float).tolist(),
            "holes": [np.asarray(h, float).tolist() for h in s.holes]}


def _surface(r: dict) -> Surface:
    return Surface(r["semantic"], np.asarray(r["ring"], np.float64).reshape(-1, 3),
                   [np.asarray(h, np.float64).reshape(-1, 3) for h in r["holes"]])


def model_record(m: BuildingModel) -> dict:
    return {"building_id": int(m.building_id), "status": m.status, "reason": m.reason, "lod": m.lod,
            "surfaces": {lod: [_surface_record(s) for s in ss] for lod, ss in m.surfaces.items()},
            "footprint": m.footprint.wkt, "ground_z_m": _number(m.ground_z_m), "roof_z_min": _number(m.roof_z_min),
            "roof_z_median": _number(m.roof_z_median), "roof_z_max": _number(m.roof_z_max),
            "roof_shapes": [int(s) for s in m.roof_shapes], "rmse_m": _number(m.rmse_m), "n_points": int(m.n_points)}


def model_from_record(r: dict) -> BuildingModel:
    return BuildingModel(int(r["building_id"]), r["status"], r["reason"], r["lod"],
                         {lod: [_surface(s) for s in ss] for lod, ss in r["surfaces"].items()},
                         shapely_wkt.loads(r["footprint"]), _float(r["ground_z_m"]), _float(r["roof_z_min"]),
                         _float(r["roof_z_median"]), _float(r["roof_z_max"]), tuple(r["roof_shapes"]),
                         _float(r["rmse_m"]), int(r["n_points"]))


def face_record(f: RoofFace, params: str) -> dict:
    """A roof face with its primitive's parameters (the JSON the ROOFS layer's `params` field holds)."""
    return {"building_id": int(f.building_id), "primitive_id": int(f.primitive_id), "roof_shape": int(f.roof_shape),
            "kind": f.kind, "polygon": f.polygon.wkt, "slope_deg": _number(f.slope_deg),
            "azimuth_deg": _number(f.azimuth_deg), "rmse_m": _number(f.rmse_m), "area_m2": float(f.area_m2),
            "n_points": int(f.n_points), "params": params}


def face_from_record(r: dict) -> Tuple[RoofFace, str]:
    return (RoofFace(int(r["building_id"]), int(r["primitive_id"]), int(r["roof_shape"]), r["kind"],
                     shapely_wkt.loads(r["polygon"]), _float(r["slope_deg"]), _float(r["azimuth_deg"]),
                     _float(r["rmse_m"]), float(r["area_m2"]), int(r["n_points"])), r["params"])


def write_tile_models(path: str, key: str, models: List[BuildingModel], faces: List[Tuple[RoofFace, str]],
                      summary: Dict[str, object]) -> str:
    """One tile's result, atomically (a tile killed while writing leaves no half file to resume from).
    `key` names the inputs it was made from; `read_tile_models` ignores a file of another key."""
    doc = {"format": FORMAT, "format_version": FORMAT_VERSION, "key": key, "summary": summary,
           "models": [model_record(m) for m in models], "faces": [face_record(f, p) for f, p in faces]}
    with atomic_output(path) as tmp:
        with open(tmp, "w", encoding="utf-8") as fh:
            json.dump(doc, fh, separators=(",", ":"))
    return path


def read_tile_models(path: str, key: str):
    """(models, faces with params, summary) of a finished tile, or None when `path` holds another
    key (the inputs or parameters changed) or is not such a file."""
    try:
        with open(path, encoding="utf-8") as fh:
            doc = json.load(fh)
    except (OSError, ValueError):
        return None
    if not isinstance(doc, dict) or doc.get("format") != FORMAT or doc.get("key") != key:
        return None
    if doc.get("format_version") != FORMAT_VERSION:
        raise RoofReconError(f"{path} is a tile result of format version {doc.get('format_version')}; "
                             f"this RoofRecon reads {FORMAT_VERSION}: delete it to redo the tile")
    return ([model_from_record(r) for r in doc["models"]], [face_from_record(r) for r in doc["faces"]],
            doc.get("summary", {}))
