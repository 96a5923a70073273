"""The synthetic satellite scene: the built-in demo, test data and a source of training roofs.

A tile of terrain with buildings of every roof kind (core/synthetic/buildings.py), trees beside and
over roofs and cars, sampled on the near-regular grid of a stereo DSM and passed through the
satellite-stereo artefact model (core/synthetic/satellite_noise.py). It comes with the truth: per-point
building, roof-shape and face labels, per-building models, noise-free DSM/DTM and building mask
rasters, plus the imperfect building mask a user would have.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import List, Optional, Union

import numpy as np
from shapely import affinity

from ..errors import RoofReconError
from ..point_cloud import CLASS_BUILDING, CLASS_GROUND, CLASS_UNCLASSIFIED, CLASS_VEGETATION, PointCloud
from ..progress import NO_PROGRESS, Progress
from ..raster import Raster, grid_for_bounds
from .satellite_noise import (GRID_MARGIN, WALL_DENSITY_SHARE, StereoArtefacts, cast_shadow,
                              expected_keep_fraction, satellite_artefacts, smooth_random_field, top_surface)
from .buildings import TruthBuilding
from .ground import crown_height, ground_colour, in_box, lambert_shade
from .layout import SCENE_KINDS, SceneLayout, blocks_per_side, finish_truth, make_layout, wrong_mask_shapes
from .noise_models import NoiseModel, noise_model as _noise_model

UTM11N_WKT = (
    'PROJCS["WGS 84 / UTM zone 11N",GEOGCS["WGS 84",DATUM["WGS_1984",SPHEROID["WGS 84",6378137,'
    '298.257223563,AUTHORITY["EPSG","7030"]],AUTHORITY["EPSG","6326"]],PRIMEM["Greenwich",0,'
    'AUTHORITY["EPSG","8901"]],UNIT["degree",0.0174532925199433,AUTHORITY["EPSG","9122"]],'
    'AUTHORITY["EPSG","4326"]],PROJECTION["Transverse_Mercator"],PARAMETER["latitude_of_origin",0],'
    'PARAMETER["central_meridian",-117],PARAMETER["scale_factor",0.9996],PARAMETER["false_easting",'
    '500000],PARAMETER["false_northing",0],UNIT["metre",1,AUTHORITY["EPSG","9001"]],AXIS["Easting",'
    'EAST],AXIS["Northing",NORTH],AUTHORITY["EPSG","32611"]]'
)
SCENE_ORIGIN = (478000.0, 3638000.0)  # south-west corner; UTM offsets make float64 necessary
RASTER_CELL_M = 0.5
MAX_POINTS = 30_000_000
MIN_CELL_M = 12.0  # a block must hold a small building and its street margins
# Extra dimensions with the truth per point.
TRUTH_BUILDING_ID = "truth_building_id"
TRUTH_ROOF_SHAPE = "truth_roof_shape"
TRUTH_PLANE_ID = "truth_plane_id"


@dataclass
class SyntheticScene:
    cloud: PointCloud          # rgb, classification and the truth_* extra dimensions
    building_mask: Raster      # the imperfect input mask a user would have (uint8 0/1)
    truth_mask: Raster         # uint8 0/1, cells whose centre lies in a footprint
    truth_dsm: Raster          # float32, terrain and buildings without noise (no trees)
    truth_dtm: Raster          # float32, terrain
    buildings: List[TruthBuilding]
    crs_wkt: str
    mask_errors: dict = field(default_factory=dict)  # missed_building_id, false_polygon, shift_m


WALL_COLOUR = (0.55, 0.52, 0.48)
WALL_INSET_M = 0.15  # the roof height of a facade is read this far inside the footprint


def generate_scene(seed: int = 0, size_m: float = 300.0, density_per_m2: Optional[float] = None,
                   noise_rms_m: Optional[float] = None, n_buildings: int = None,
                   progress: Progress = NO_PROGRESS, noise_model: Union[str, NoiseModel, None] = None,
                   kind: str = "mixed") -> SyntheticScene:
    """A seeded synthetic satellite-stereo scene of size_m x size_m with its ground truth.

    noise_model: a preset name of core/synthetic/noise_models.py or a NoiseModel (None: 'legacy',
    the scenes of before the presets bit for bit); density_per_m2 and noise_rms_m override its
    density and total height noise. kind: a scene kind of core/synthetic/layout.py SCENE_KINDS
    ('mixed' holds every roof kind).
    """
    model = _noise_model(noise_model)
    if kind not in SCENE_KINDS:
        raise RoofReconError(f"Unknown scene kind {kind!r}; kinds are {', '.join(SCENE_KINDS)}")
    density_per_m2 = model.density_per_m2 if density_per_m2 is None else density_per_m2
    if noise_rms_m is not None:
        if not 0.0 <= noise_rms_m <= 5.0:
            raise RoofReconError(f"Noise RMS must be between 0 and 5 m, got {noise_rms_m}")
        model = model.with_noise_rms(noise_rms_m)
    noise_rms_m = model.noise_rms_m
    if not size_m >= 20.0:
        raise RoofReconError(f"Scene size must be at least 20 m, got {size_m}")
    if not 0.5 <= density_per_m2 <= 100.0:
        raise RoofReconError(f"Point density must be between 0.5 and 100 points per m2, got {density_per_m2}")
    if density_per_m2 * size_m * size_m > MAX_POINTS:
        raise RoofReconError(f"A {size_m:g} m tile at {density_per_m2:g} points per m2 would hold more than "
                             f"{MAX_POINTS:,} points; choose a smaller tile or a lower density")
    if n_buildings is None:
        n_buildings = max(1, int(round(size_m * size_m / 2200.0)))
    if n_buildings < 0 or size_m / blocks_per_side(n_buildings) < MIN_CELL_M:
        raise RoofReconError(f"Cannot place {n_buildings} buildings on a {size_m:g} m tile; "
                             f"at most about {int((size_m / MIN_CELL_M) ** 2 / 1.2)} fit")
    rng = np.random.default_rng(seed)
    layout = make_layout(size_m, int(n_buildings), rng, kind)
    progress.update(0.1)
    params = model.artefacts()

    truth_dtm, truth_dsm, truth_mask = _truth_rasters(layout, size_m)
    # The sampling grid is denser than the target by what the voids will take.
    shadow = cast_shadow(truth_dsm, params.sun_azimuth_deg, params.sun_elevation_deg).mean()
    keep = expected_keep_fraction(params, float(shadow)) * (1.0 - _known_void_area(layout) / size_m ** 2)
    x, y, spacing = _stereo_grid(size_m, density_per_m2 / keep * GRID_MARGIN, rng)
    labels = _clean_surface(layout, x, y, spacing, rng, progress.part(0.1, 0.6))
    xyz = np.column_stack([x.ravel(), y.ravel(), labels["z"].ravel()])
    flat = {k: v.ravel() if v.ndim == 2 else v.reshape(-1, v.shape[-1]) for k, v in labels.items()}
    rgb = _colours(xyz, flat, layout, params, rng)
    progress.update(0.7)

    result = satellite_artefacts(xyz, flat["cls"], params, rng,
                                 target_points=int(round(density_per_m2 * size_m * size_m)),
                                 known_voids=flat["glass_or_water"] & (rng.random(len(xyz)) < 0.9))
    idx = result.index
    xyz = np.column_stack([xyz[idx, 0] + SCENE_ORIGIN[0], xyz[idx, 1] + SCENE_ORIGIN[1], result.z])
    rgb = rgb[idx] * np.where(result.in_shadow, 0.45, 1.0)[:, None]
    rgb = np.clip(rgb + rng.normal(0.0, 0.03, rgb.shape), 0.0, 1.0)
    cls, bid, shape, pid = flat["cls"][idx], flat["bid"][idx], flat["shape"][idx], flat["pid"][idx]
    if model.walls_seen:
        wxyz, wbid = _facade_points(layout, WALL_DENSITY_SHARE * density_per_m2, params,
                                    np.random.default_rng([abs(int(seed)), 7]))
        xyz = np.concatenate([xyz, wxyz + [SCENE_ORIGIN[0], SCENE_ORIGIN[1], 0.0]])
        rgb = np.concatenate([rgb, np.broadcast_to(WALL_COLOUR, (len(wxyz), 3))])
        cls = np.concatenate([cls, np.full(len(wxyz), CLASS_BUILDING, np.uint8)])
        bid, pid = np.concatenate([bid, wbid]), np.concatenate([pid, np.full(len(wxyz), -1)])
        shape = np.concatenate([shape, np.full(len(wxyz), 255)])  # a wall has no roof shape
    cloud = PointCloud(xyz, rgb.astype(np.float32), cls.astype(np.uint8), None, {
        TRUTH_BUILDING_ID: bid.astype(np.int32),
        TRUTH_ROOF_SHAPE: shape.astype(np.uint8),
        TRUTH_PLANE_ID: pid.astype(np.int32),
    }, UTM11N_WKT)
    progress.update(0.85)

    building_mask, errors = _input_mask(layout, truth_mask, rng)
    finish_truth(layout, SCENE_ORIGIN)
    progress.update(1.0)
    return SyntheticScene(cloud, building_mask, truth_mask, truth_dsm, truth_dtm, layout.buildings,
                          UTM11N_WKT, errors)


def _facade_points(layout: SceneLayout, density_per_m2: float, params: StereoArtefacts, rng):
    """Scene-local points on the buildings' facades (ground to roof edge) at `density_per_m2` of
    wall, with the white part of the height noise, and their building ids: what off-nadir views see."""
    from shapely.geometry.polygon import orient

    step = 1.0 / np.sqrt(density_per_m2)
    white_m = params.noise_rms_m * np.sqrt(params.white_share)
    parts, ids = [], []
    for b, (model, footprint) in enumerate(zip(layout.models, layout.local_footprints)):  # per building
        ring = np.asarray(orient(footprint, 1.0).exterior.coords)
        seg = np.diff(ring, axis=0)
        length = np.hypot(seg[:, 0], seg[:, 1])
        along = np.arange(0.5 * step, length.sum(), step)
        k = np.clip(np.searchsorted(np.cumsum(length), along, side="right"), 0, len(seg) - 1)
        t = (along - np.concatenate([[0.0], np.cumsum(length)])[k]) / np.maximum(length[k], 1e-9)
        xy = ring[k] + t[:, None] * seg[k]
        inward = np.column_stack([-seg[k, 1], seg[k, 0]]) / np.maximum(length[k], 1e-9)[:, None]
        u, v = model.to_local(*(xy + WALL_INSET_M * inward).T)
        zr, _, _, inside = model.evaluate(u, v)
        xy, top = xy[inside], zr[inside]
        levels = np.ceil(top / step).astype(np.int64)
        column = np.repeat(np.arange(len(xy)), levels)
        level = np.arange(len(column)) - np.repeat(np.cumsum(levels) - levels, levels)
        z = model.ground_z + np.minimum((level + rng.random(len(column))) * step, top[column])
        parts.append(np.column_stack([xy[column], z + white_m * rng.standard_normal(len(column))]))
        ids.append(np.full(len(column), layout.buildings[b].building_id, np.int32))
    if not parts:
        return np.zeros((0, 3)), np.zeros(0, np.int32)
    return np.concatenate(parts), np.concatenate(ids)


def _stereo_grid(size_m: float, density_per_m2: float, rng: np.random.Generator):
    """Scene-local x, y of a jittered regular grid, as (rows, cols) arrays (row = y index)."""
    spacing = 1.0 / np.sqrt(density_per_m2)
    n = int(np.ceil(size_m / spacing))
    centres = (np.arange(n) + 0.5) * spacing
    x, y = np.meshgrid(centres, centres)
    jitter = np.clip(rng.normal(0.0, 0.15 * spacing, (2,) + x.shape), -0.45 * spacing, 0.45 * spacing)
    return np.clip(x + jitter[0], 0, size_m), np.clip(y + jitter[1], 0, size_m), spacing


def _block(bounds, spacing: float, shape):
    """Slice of the grid arrays covering scene-local bounds (jitter stays within one spacing)."""
    xmin, ymin, xmax, ymax = bounds
    rows, cols = shape
    c0, c1 = max(int(xmin / spacing) - 1, 0), min(int(xmax / spacing) + 2, cols)
    r0, r1 = max(int(ymin / spacing) - 1, 0), min(int(ymax / spacing) + 2, rows)
    return slice(r0, r1), slice(c0, c1)


def _clean_surface(layout: SceneLayout, x, y, spacing, rng, progress: Progress) -> dict:
    """Noise-free top surface at the grid points with per-point labels."""
    ground = layout.terrain.height(x, y)
    z = ground.copy()
    cls = np.full(x.shape, CLASS_GROUND, np.uint8)
    bid = np.full(x.shape, -1, np.int32)
    shape = np.full(x.shape, 255, np.uint8)
    pid = np.full(x.shape, -1, np.int32)
    colour_key = np.full(x.shape, -1, np.int32)  # index into layout.colours; -1 ground
    for b, (model, truth) in enumerate(zip(layout.models, layout.buildings)):
        rs, cs = _block(layout.local_bounds[b], spacing, x.shape)
        u, v = model.to_local(x[rs, cs], y[rs, cs])
        zr, face, clutter, inside = model.evaluate(u, v)
        plane_ids = np.array([f["plane_id"] for f in truth.faces] + [-1])
        shapes = np.array([f["roof_shape"] for f in truth.faces] + [0])
        # Clutter (parapets, HVAC boxes) keeps building id and the flat label (0) of the roof it
        # stands on, but no face id: it is not part of any modelled roof surface.
        z[rs, cs] = np.where(inside, zr + model.ground_z, z[rs, cs])
        cls[rs, cs][inside] = CLASS_BUILDING
        bid[rs, cs][inside] = truth.building_id
        shape[rs, cs][inside] = shapes[face[inside]]
        pid[rs, cs][inside] = plane_ids[face[inside]]
        colour_key[rs, cs][inside] = layout.face_colour_index[b][face[inside]]
        progress.update(0.7 * (b + 1) / max(len(layout.models), 1))
    for k, (cx, cy, angle, hl, hw, h, _) in enumerate(layout.cars):
        rs, cs = _block((cx - 3, cy - 3, cx + 3, cy + 3), spacing, x.shape)
        hit = in_box(x[rs, cs], y[rs, cs], cx, cy, angle, hl, hw) & (cls[rs, cs] == CLASS_GROUND)
        z[rs, cs][hit] = ground[rs, cs][hit] + h
        cls[rs, cs][hit] = CLASS_UNCLASSIFIED
        colour_key[rs, cs][hit] = layout.car_colour_index[k]
    for t, tree in enumerate(layout.trees):
        r = tree.crown_radius_m
        rs, cs = _block((tree.x - r, tree.y - r, tree.x + r, tree.y + r), spacing, x.shape)
        zc = crown_height(tree, x[rs, cs], y[rs, cs], layout.terrain.height(tree.x, tree.y))
        hit = zc > z[rs, cs]
        z[rs, cs][hit] = zc[hit]
        cls[rs, cs][hit] = CLASS_VEGETATION
        bid[rs, cs][hit] = -1
        shape[rs, cs][hit] = 255
        pid[rs, cs][hit] = -1
        colour_key[rs, cs][hit] = layout.tree_colour_index[t]
    void = np.zeros(x.shape, bool)
    for b, rect in layout.glass:  # skylights: the roof stays, matching fails on it
        rs, cs = _block(layout.local_bounds[b], spacing, x.shape)
        u, v = layout.models[b].to_local(x[rs, cs], y[rs, cs])
        glass = (u >= rect[0]) & (u <= rect[1]) & (v >= rect[2]) & (v <= rect[3]) & (bid[rs, cs] == b)
        void[rs, cs] |= glass
        colour_key[rs, cs][glass] = layout.glass_colour_index
    for px, py, a, b in layout.ponds:
        water = ((x - px) / a) ** 2 + ((y - py) / b) ** 2 <= 1.0
        void |= water & (cls == CLASS_GROUND)
        colour_key[water & (cls == CLASS_GROUND)] = layout.water_colour_index
    progress.update(1.0)
    return {"z": z, "cls": cls, "bid": bid, "shape": shape, "pid": pid, "colour_key": colour_key,
            "glass_or_water": void}


def _known_void_area(layout: SceneLayout) -> float:
    glass = sum((r[1] - r[0]) * (r[3] - r[2]) for _, r in layout.glass)
    return 0.9 * (glass + sum(np.pi * a * b for _, _, a, b in layout.ponds))


def _colours(xyz, labels, layout: SceneLayout, params: StereoArtefacts, rng) -> np.ndarray:
    """Material colour times sun shading of the clean surface."""
    n = len(xyz)
    surface = top_surface(xyz)
    field = Raster(smooth_random_field(surface.shape, 20.0 / surface.cell_size, rng), surface.transform)
    rgb = ground_colour(xyz[:, 0], xyz[:, 1], layout.cell_m, field.sample_bilinear(xyz[:, :2]))
    key = labels["colour_key"]
    has = key >= 0
    rgb[has] = layout.colours[key[has]]
    shade = Raster(lambert_shade(surface.array, surface.cell_size, params.sun_azimuth_deg,
                                 params.sun_elevation_deg), surface.transform)
    return rgb * shade.sample(xyz[:, :2], outside=1.0)[:, None] if n else rgb


def _truth_rasters(layout: SceneLayout, size_m: float):
    ox, oy = SCENE_ORIGIN
    transform, shape = grid_for_bounds(ox, oy, ox + size_m, oy + size_m, RASTER_CELL_M)
    grid = Raster(np.zeros(shape, np.float32), transform, UTM11N_WKT)
    cx, cy = grid.cell_centers()
    cx, cy = cx - ox, cy - oy
    dtm = layout.terrain.height(cx, cy)
    dsm = dtm.copy()
    mask = np.zeros(shape, np.uint8)
    for b, model in enumerate(layout.models):
        xmin, ymin, xmax, ymax = layout.local_bounds[b]
        r0, c0, _ = grid.cell_index(np.array([[xmin + ox, ymax + oy]]))
        r1, c1, _ = grid.cell_index(np.array([[xmax + ox, ymin + oy]]))
        rs, cs = slice(int(r0[0]), int(r1[0]) + 1), slice(int(c0[0]), int(c1[0]) + 1)
        u, v = model.to_local(cx[rs, cs], cy[rs, cs])
        zr, _, _, inside = model.evaluate(u, v)
        dsm[rs, cs] = np.where(inside, np.maximum(dsm[rs, cs], zr + model.ground_z), dsm[rs, cs])
        mask[rs, cs] |= inside.astype(np.uint8)
    return (Raster(dtm.astype(np.float32), transform, UTM11N_WKT, -9999.0),
            Raster(dsm.astype(np.float32), transform, UTM11N_WKT, -9999.0),
            Raster(mask, transform, UTM11N_WKT, None))


def _input_mask(layout: SceneLayout, truth_mask: Raster, rng):
    """The user's mask: footprints shifted, eroded or dilated, one missed, one false building."""
    from rasterio import features

    shapes, errors = wrong_mask_shapes(layout, rng)
    ox, oy = SCENE_ORIGIN
    geoms = [(affinity.translate(g, ox, oy), 1) for g in shapes if not g.is_empty]
    array = features.rasterize(geoms, out_shape=truth_mask.shape, transform=truth_mask.transform,
                               fill=0, dtype="uint8") if geoms else np.zeros(truth_mask.shape, np.uint8)
    errors["false_polygon"] = affinity.translate(errors["false_polygon"], ox, oy)
    return Raster(array, truth_mask.transform, UTM11N_WKT, None), errors


def truth_buildings_geojson(scene: SyntheticScene) -> dict:
    """The truth footprints as a GeoJSON FeatureCollection (legacy 'crs' member, which GDAL reads)."""
    from shapely.geometry import mapping

    features = []
    for b in scene.buildings:
        features.append({"type": "Feature", "geometry": mapping(b.footprint), "properties": {
            "building_id": b.building_id, "roof_kind": b.roof_kind, "ground_z_m": round(b.ground_z_m, 3),
            "eave_z_m": round(b.eave_z_m, 3), "top_z_m": round(b.top_z_m, 3),
            "height_m": round(b.top_z_m - b.ground_z_m, 3),
            "roof_shapes": ",".join(str(s) for s in b.roof_shapes), "n_faces": len(b.faces),
            "in_input_mask": b.building_id != scene.mask_errors.get("missed_building_id", -1)}})
    return {"type": "FeatureCollection", "name": "truth_buildings",
            "crs": {"type": "name", "properties": {"name": "urn:ogc:def:crs:EPSG::32611"}},
            "features": features}


def write_scene(scene: SyntheticScene, folder: str) -> dict:
    """Write the scene's files into `folder`; returns name -> path."""
    import json
    import os

    from ..io.files import atomic_output
    from ..io.point_cloud_io import write_point_cloud
    from ..raster import write_raster

    os.makedirs(folder, exist_ok=True)
    paths = {name: os.path.join(folder, name + ext) for name, ext in (
        ("points", ".laz"), ("building_mask", ".tif"), ("truth_dsm", ".tif"), ("truth_dtm", ".tif"),
        ("truth_mask", ".tif"), ("truth_buildings", ".geojson"))}
    write_point_cloud(paths["points"], scene.cloud)
    write_raster(paths["building_mask"], scene.building_mask)
    write_raster(paths["truth_dsm"], scene.truth_dsm)
    write_raster(paths["truth_dtm"], scene.truth_dtm)
    write_raster(paths["truth_mask"], scene.truth_mask)
    with atomic_output(paths["truth_buildings"]) as tmp:
        with open(tmp, "w", encoding="utf-8") as f:
            json.dump(truth_buildings_geojson(scene), f)
    return paths
