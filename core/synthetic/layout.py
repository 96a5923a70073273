"""Where things stand in the synthetic scene: buildings on a jittered block layout (one per cell,
so they never overlap), trees in parks, along streets and beside or over roofs, cars, and the
errors of the user's building mask. All in scene-local coordinates (origin at the south-west corner).
"""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import List

import numpy as np
from shapely.geometry import Point, box
from shapely.ops import unary_union

from .buildings import (ROOF_KINDS, RoofModel, TruthBuilding, design_roof, face_roof_shape)
from .ground import (CLUTTER, GLASS, ROOF_MATERIALS, WATER, Terrain, Tree, car_boxes, make_terrain,
                               make_tree)

KIND_WEIGHTS = {"flat": 0.3, "shed": 0.1, "gable": 0.2, "hip": 0.14, "multi_plane": 0.1,
                "vault": 0.08, "dome": 0.08}
MARGIN_M = 3.0  # free strip inside each cell: streets, gaps between buildings
# Scene kinds: the roof kinds a district holds (None: every kind, the default layout).
SCENE_KINDS = {"mixed": None, "residential": ("gable", "hip", "shed"),
               "downtown": ("flat", "multi_plane"), "stadium": ("vault", "flat", "hip"),
               "domes": ("dome", "vault", "flat", "gable")}
TOWER_SHARE = {"downtown": 0.25}  # share of a kind's buildings that are towers (tall flat roofs)


@dataclass
class SceneLayout:
    size_m: float
    cell_m: float
    terrain: Terrain
    models: List[RoofModel] = field(default_factory=list)
    buildings: List[TruthBuilding] = field(default_factory=list)
    local_bounds: list = field(default_factory=list)     # scene-local footprint bounds per building
    local_footprints: list = field(default_factory=list)
    trees: List[Tree] = field(default_factory=list)
    cars: list = field(default_factory=list)
    colours: np.ndarray = None            # palette of material colours (K, 3)
    face_colour_index: list = field(default_factory=list)  # per building: index per face, last = clutter
    tree_colour_index: list = field(default_factory=list)
    car_colour_index: list = field(default_factory=list)
    spare_cells: list = field(default_factory=list)        # (x0, y0) of cells without a building
    false_polygon: object = None          # what the user's mask wrongly calls a building
    glass: list = field(default_factory=list)   # (building index, (u0, u1, v0, v1)) skylights
    ponds: list = field(default_factory=list)   # (x, y, semi_a, semi_b) water
    water_colour_index: int = 0
    glass_colour_index: int = 0


def _district_specs(n: int, scene_kind: str, rng: np.random.Generator):
    """(kind, size class) per building of a district that holds only its scene kind's roof kinds,
    each at least once; large and tiny ones drawn among them, towers where the kind has them."""
    allowed = SCENE_KINDS[scene_kind]
    kinds = list(allowed) * (n // len(allowed) + 1)
    kinds = kinds[:len(allowed)] + list(rng.choice(allowed, n - len(allowed))) if n > len(allowed) else kinds[:n]
    sizes = list(rng.choice(["normal", "normal", "normal", "large", "tiny"], n))
    n_towers = int(round(TOWER_SHARE.get(scene_kind, 0.0) * n))
    for i in range(len(allowed), len(allowed) + n_towers):
        if i < n:
            kinds[i], sizes[i] = "flat", "tall"
    order = rng.permutation(n)
    return [str(kinds[i]) for i in order], [str(sizes[i]) for i in order]


def _building_specs(n: int, rng: np.random.Generator):
    """(kind, size class) per building: every kind at least once when n >= 7 (twice from 21),
    a few large, tiny and tall ones."""
    repeats = 2 if n >= 3 * len(ROOF_KINDS) else 1  # big tiles: at least two of each kind
    kinds = list(ROOF_KINDS * repeats)[:n]
    extra = list(range(len(kinds), n))  # buildings free to become large, tiny or tall
    names, weights = zip(*KIND_WEIGHTS.items())
    kinds += list(rng.choice(names, n - len(kinds), p=np.asarray(weights) / sum(weights)))
    sizes = ["normal"] * n
    n_special = max(n // 12, 1) if n >= 7 else 0
    rng.shuffle(extra)
    for i in extra[:n_special]:
        kinds[i], sizes[i] = str(rng.choice(["flat", "vault", "hip"])), "large"
    for i in extra[n_special:2 * n_special]:
        kinds[i], sizes[i] = str(rng.choice(["flat", "shed", "gable"])), "tiny"
    for i in extra[2 * n_special:3 * n_special]:
        kinds[i], sizes[i] = "flat", "tall"
    order = rng.permutation(n)
    return [str(kinds[i]) for i in order], [sizes[i] for i in order]


def _dimensions(kind: str, size: str, cell: float, rng):
    room = cell - 2 * MARGIN_M
    if size == "tiny":
        length = rng.uniform(3.5, 6.0)
        return length, length * rng.uniform(0.7, 1.0), rng.uniform(3.0, 4.0)
    if size == "large":
        length = room * rng.uniform(0.85, 0.97)
        return length, length * rng.uniform(0.55, 0.85), rng.uniform(6.0, 14.0)
    if size == "tall":
        length = min(room, rng.uniform(14.0, 24.0))
        return length, length * rng.uniform(0.6, 1.0), rng.uniform(30.0, 38.0)
    length = rng.uniform(8.0, max(room * 0.75, 9.0))
    width = max(length * rng.uniform(0.45, 0.9), 6.0)
    if kind in ("gable", "hip", "multi_plane", "shed"):
        eave = rng.uniform(3.0, 9.0)
    elif kind == "flat":
        eave = 3.0 + 22.0 * rng.beta(1.5, 3.0)
    else:
        eave = rng.uniform(4.0, 14.0)
    if kind == "dome" and rng.random() < 0.5:
        width = length
    return length, width, eave


def blocks_per_side(n_buildings: int) -> int:
    """Blocks along a side of the tile: one per building plus about 20 % spare (parks, parking)."""
    per_side = max(int(round(np.sqrt(n_buildings * 1.2) + 0.25)), 1)
    return per_side + 1 if per_side * per_side < n_buildings else per_side


def make_layout(size_m: float, n_buildings: int, rng: np.random.Generator,
                scene_kind: str = "mixed") -> SceneLayout:
    per_side = blocks_per_side(n_buildings)
    cell = size_m / per_side
    layout = SceneLayout(size_m, cell, make_terrain(size_m, rng))
    cells = [(i * cell, j * cell) for j in range(per_side) for i in range(per_side)]
    order = rng.permutation(len(cells))
    street_angle = rng.uniform(-0.15, 0.15)
    palette = [ROOF_MATERIALS, CLUTTER[None]]
    if SCENE_KINDS[scene_kind] is None:
        kinds, sizes = _building_specs(min(n_buildings, len(cells)), rng)
    else:
        kinds, sizes = _district_specs(min(n_buildings, len(cells)), scene_kind, rng)
    plane_id = 0
    for b, (kind, size) in enumerate(zip(kinds, sizes)):
        x0, y0 = cells[order[b]]
        model, plane_id = _place_building(b, kind, size, x0, y0, cell, street_angle, layout, rng, plane_id)
        material = int(rng.integers(len(ROOF_MATERIALS)))
        base = ROOF_MATERIALS[material]
        # Faces of one roof share a material with small differences (weathering, repairs).
        face_cols = np.clip(base[None] * rng.uniform(0.88, 1.12, (len(model.faces), 1)), 0, 1)
        start = sum(len(p) for p in palette)
        palette.append(face_cols)
        layout.face_colour_index.append(np.append(start + np.arange(len(model.faces)), len(ROOF_MATERIALS)))
    layout.spare_cells = [cells[i] for i in order[len(kinds):]]
    layout.colours = np.concatenate(palette)
    _add_trees(layout, rng)
    _add_cars_and_false_building(layout, rng, street_angle)
    _add_glass_and_water(layout, rng)
    return layout


def _add_glass_and_water(layout: SceneLayout, rng) -> None:
    """Surfaces stereo matching fails on: glass skylights on large flat roofs, a pond in a park."""
    layout.water_colour_index, layout.glass_colour_index = len(layout.colours), len(layout.colours) + 1
    layout.colours = np.concatenate([layout.colours, WATER[None], GLASS[None]])
    flat = [b for b, m in enumerate(layout.models) if m.kind == "flat" and layout.local_footprints[b].area > 150]
    for b in list(rng.permutation(flat))[:2]:
        u0, u1, v0, v1 = layout.models[b].wings[0][0]
        fu, fv = rng.uniform(0.3, 0.5), rng.uniform(0.3, 0.5)
        cu, cv = rng.uniform(u0 + fu * (u1 - u0) / 2 + 1, u1 - fu * (u1 - u0) / 2 - 1), 0.0
        layout.glass.append((int(b), (cu - fu * (u1 - u0) / 2, cu + fu * (u1 - u0) / 2,
                                      cv - fv * (v1 - v0) / 2, cv + fv * (v1 - v0) / 2)))
    if len(layout.spare_cells) > 1:
        x0, y0 = layout.spare_cells[1]
        c = layout.cell_m
        layout.ponds.append((x0 + c / 2, y0 + c / 2, rng.uniform(0.15, 0.3) * c, rng.uniform(0.1, 0.2) * c))


def _place_building(b, kind, size, x0, y0, cell, street_angle, layout, rng, plane_id):
    length, width, eave = _dimensions(kind, size, cell, rng)
    angle = street_angle + (rng.normal(0, 0.03) if rng.random() < 0.8 else rng.uniform(0, np.pi))
    room = cell - 2 * MARGIN_M
    for _ in range(4):  # shrink until the rotated footprint fits its cell
        model = design_roof(kind, length, width, eave, rng)
        model.angle = angle
        fp = model.to_map(model.footprint_local(), (0.0, 0.0))
        bx0, by0, bx1, by1 = fp.bounds
        scale = room / max(bx1 - bx0, by1 - by0)
        if scale >= 1.0:
            break
        length, width = length * scale * 0.98, width * scale * 0.98
    slack_x, slack_y = max(room - (bx1 - bx0), 0), max(room - (by1 - by0), 0)
    model.cx = x0 + MARGIN_M + rng.uniform(0, slack_x) - bx0
    model.cy = y0 + MARGIN_M + rng.uniform(0, slack_y) - by0
    footprint = model.to_map(model.footprint_local(), (0.0, 0.0))
    corners = np.asarray(footprint.exterior.coords)
    model.ground_z = float(layout.terrain.height(corners[:, 0], corners[:, 1]).min())
    faces = []
    for i, poly in enumerate(model.face_polygons_local()):
        faces.append({"plane_id": plane_id, "kind": model.faces[i].kind,
                      "roof_shape": face_roof_shape(model.faces[i]),
                      "polygon": poly, "params": None, "_local": i})
        plane_id += 1
    layout.models.append(model)
    layout.local_footprints.append(footprint)
    layout.local_bounds.append(footprint.bounds)
    layout.buildings.append(TruthBuilding(
        b, kind, footprint, model.ground_z, model.ground_z + model.eave_m, model.ground_z + model.top_m,
        tuple(sorted({f["roof_shape"] for f in faces})), faces))
    return model, plane_id


def finish_truth(layout: SceneLayout, origin) -> None:
    """Move footprints, face polygons and parameters from scene-local to map coordinates."""
    for model, truth in zip(layout.models, layout.buildings):
        truth.footprint = model.to_map(model.footprint_local(), origin)
        for f in truth.faces:
            i = f.pop("_local")
            f["polygon"] = model.to_map(f["polygon"], origin)
            f["params"] = model.face_params(i, origin)


def _add_trees(layout: SceneLayout, rng) -> None:
    s, cell = layout.size_m, layout.cell_m
    for x0, y0 in layout.spare_cells[1:]:  # parks
        for _ in range(int(rng.integers(5, 14))):
            layout.trees.append(make_tree(x0 + rng.uniform(3, cell - 3), y0 + rng.uniform(3, cell - 3), rng))
    n_lines = int(round(s / cell))
    for k in range(1, n_lines):  # street trees
        for t in rng.uniform(0, s, int(rng.integers(2, 6))):
            xy = (k * cell + rng.normal(0, 1.5), t) if rng.random() < 0.5 else (t, k * cell + rng.normal(0, 1.5))
            layout.trees.append(make_tree(xy[0], xy[1], rng))
    for model, fp in zip(layout.models, layout.local_footprints):  # beside and over roofs
        if fp.area < 40.0 or rng.random() > 0.45:
            continue
        for _ in range(int(rng.integers(1, 3))):
            edge = fp.exterior.interpolate(rng.uniform(0, fp.exterior.length))
            c = np.array(fp.centroid.coords[0])
            p = np.array(edge.coords[0])
            out = (p - c) / max(np.linalg.norm(p - c), 1e-9)
            xy = p + out * rng.uniform(0.5, 2.5)
            over = model.eave_m < 12.0 and rng.random() < 0.6
            top = model.top_m + rng.uniform(1.0, 3.0) if over else None
            layout.trees.append(make_tree(xy[0], xy[1], rng, top))
    base = len(layout.colours)
    layout.colours = np.concatenate([layout.colours] + [t.colour[None] for t in layout.trees])
    layout.tree_colour_index = list(base + np.arange(len(layout.trees)))


def _add_cars_and_false_building(layout: SceneLayout, rng, street_angle: float) -> None:
    s, cell = layout.size_m, layout.cell_m
    centres = []
    if layout.spare_cells:
        x0, y0 = layout.spare_cells[0]
        if rng.random() < 0.5:  # a parking lot the mask calls a building
            w, h = min(cell - 8, rng.uniform(12.0, 20.0)), min(cell - 8, rng.uniform(8.0, 12.0))
            lot = box(x0 + 4, y0 + 4, x0 + 4 + w, y0 + 4 + h)
            for i in range(int(w // 2.8)):
                for j in range(2):
                    if rng.random() < 0.7:
                        centres.append((x0 + 5.5 + i * 2.8, y0 + 4 + h * (0.25 + 0.5 * j)))
            layout.false_polygon = lot
            car_angle = np.pi / 2
        else:  # a tree group the mask calls a building
            cx, cy = x0 + cell / 2, y0 + cell / 2
            group = [make_tree(cx + rng.normal(0, 3), cy + rng.normal(0, 3), rng, rng.uniform(8, 14)) for _ in range(5)]
            layout.trees.extend(group)
            layout.colours = np.concatenate([layout.colours] + [t.colour[None] for t in group])
            layout.tree_colour_index += list(len(layout.colours) - len(group) + np.arange(len(group)))
            layout.false_polygon = unary_union([Point(t.x, t.y).buffer(t.crown_radius_m * 0.8) for t in group]).convex_hull
            car_angle = street_angle
    else:
        layout.false_polygon = Point(s * 0.5, s * 0.5).buffer(3.0)
        car_angle = street_angle
    cars = car_boxes(centres, car_angle, rng)
    n_lines = int(round(s / cell))
    for k in range(1, n_lines):  # cars parked along the streets
        for t in rng.uniform(0, s, int(rng.integers(1, 4))):
            cars += car_boxes([(t, k * cell + 2.0)], 0.0, rng)
    base = len(layout.colours)
    layout.cars = cars
    layout.colours = np.concatenate([layout.colours] + [c[6][None] for c in cars])
    layout.car_colour_index = list(base + np.arange(len(cars)))


def wrong_mask_shapes(layout: SceneLayout, rng):
    """Footprints as a user's mask has them: shifted, eroded or dilated, one missed, one false."""
    n = len(layout.local_footprints)
    areas = np.array([fp.area for fp in layout.local_footprints])
    mid = np.flatnonzero((areas > 40.0) & (areas <= np.quantile(areas, 0.6))) if n else []
    missed = int(rng.choice(mid)) if len(mid) and n >= 4 else -1  # small scenes keep all
    angle = rng.uniform(0, 2 * np.pi)
    shift = rng.uniform(0.5, 1.0)
    dx, dy = shift * np.cos(angle), shift * np.sin(angle)
    from shapely import affinity
    shapes = []
    for b, fp in enumerate(layout.local_footprints):
        if b == missed:
            continue
        grown = fp.buffer(float(rng.uniform(-0.5, 0.5)), join_style=2)
        shapes.append(affinity.translate(grown, dx, dy))
    shapes.append(layout.false_polygon)
    return shapes, {"missed_building_id": missed, "false_polygon": layout.false_polygon, "shift_m": (dx, dy)}
