"""Building models: closed outward solids at every LoD, heights from the primitives, defined fallbacks."""
from __future__ import annotations

import numpy as np
import pytest
from shapely.geometry import Polygon, box

from roofrecon.core.models.building_model import build_building_models, model_triangles, solid_is_closed
from roofrecon.core.models.building_solid import ROOF, WALL, solid_problems, solid_volume_m3
from roofrecon.core.errors import RoofReconError


@pytest.fixture(scope="module")
def built(model_roofs):
    xyz, cid, pid, prims, truth = model_roofs.scene(noise_m=0.05)
    faces, models = build_building_models(xyz, cid, pid, prims, model_roofs.flat_dtm())
    return xyz, cid, prims, truth, faces, models


def test_every_building_is_a_closed_outward_solid_at_every_lod(built):
    _, _, _, truth, _, models = built
    assert [m.building_id for m in models] == sorted(truth)
    for m in models:
        assert m.status == "ok" and m.lod == "2.2", (m.building_id, m.reason)
        for lod in ("1.2", "1.3", "2.2"):
            assert solid_is_closed(m.surfaces[lod]), (m.building_id, lod)
            assert solid_volume_m3(m.surfaces[lod]) > 0
            assert solid_problems(m.surfaces[lod]) == [], (m.building_id, lod)
        tri = model_triangles(m)
        assert tri.ndim == 3 and tri.shape[1:] == (3, 3)


def test_roof_heights_follow_the_primitives(built):
    _, _, prims, truth, faces, models = built
    by_id = {p.primitive_id: p for p in prims}
    for m in models:
        # A 4 m step smears a few points across its wall; elsewhere only the 5 cm noise remains.
        assert m.rmse_m < (0.5 if m.building_id == 2 else 0.1), (m.building_id, m.rmse_m)
    for f in faces:
        xyz = np.asarray(f.polygon.exterior.coords)
        np.testing.assert_allclose(xyz[:, 2], by_id[f.primitive_id].height_at(xyz[:, :2]), atol=0.05)
        assert f.rmse_m < 0.1 and f.n_points > 0 and f.area_m2 > 0


def test_gable_volume_matches_its_geometry(model_roofs, built):
    _, _, _, _, _, models = built
    gable = models[0]
    fp = gable.footprint
    # Volume of the true gable clipped to the reconstructed footprint, integrated on a fine grid.
    xmin, ymin, xmax, ymax = fp.bounds
    g = np.mgrid[xmin:xmax:0.05, ymin:ymax:0.05].reshape(2, -1).T
    from roofrecon.core.models.triangulation import points_in_rings
    g = g[points_in_rings(g, [np.asarray(fp.exterior.coords)[:-1]])]
    t = np.tan(np.radians(30))
    z = 16 + t * np.minimum(g[:, 1], 8 - g[:, 1])
    expected = np.sum(z - model_roofs.GROUND_Z) * 0.05 ** 2
    assert solid_volume_m3(gable.surfaces["2.2"]) == pytest.approx(expected, rel=0.02)


def test_lod1_blocks(built):
    _, _, _, _, _, models = built
    step = models[2]
    roof12 = {round(float(z), 2) for s in step.surfaces["1.2"] if s.semantic == ROOF for z in s.ring[:, 2]}
    roof13 = {round(float(z), 1) for s in step.surfaces["1.3"] if s.semantic == ROOF for z in s.ring[:, 2]}
    assert len(roof12) == 1
    assert roof13 == {15.0, 19.0}
    assert any(s.semantic == WALL and s.ring[:, 2].min() > 14 for s in step.surfaces["1.3"])  # the step wall


def test_curved_roofs_are_meshed_on_their_primitive(built):
    _, _, prims, truth, _, models = built
    for bid in (3, 4):
        prim = truth[bid][0][0]
        roof = [s.ring for s in models[bid].surfaces["2.2"] if s.semantic == ROOF]
        assert len(roof) > 20
        pts = np.concatenate(roof)
        z = prim.height_at(pts[:, :2])
        ok = np.isfinite(z)
        np.testing.assert_allclose(pts[ok, 2], z[ok], atol=1e-6)


def test_bad_buildings_get_a_row_with_a_reason(model_roofs):
    xyz, cid, pid, prims, _ = model_roofs.scene(names=("gable",))
    wall = np.column_stack([np.full(50, 40.0), np.linspace(0, 5, 50), np.linspace(11, 15, 50)])
    far = xyz[cid == 0] + [500.0, 0.0, 0.0]          # outside the DTM
    xyz = np.vstack([xyz, wall, far])
    cid = np.concatenate([cid, np.full(50, 1), np.full(len(far), 2)])
    pid = np.concatenate([pid, np.full(50, -1), np.full(len(far), -1)])
    footprints = {3: box(100, 100, 110, 110)}          # a mask building without points
    faces, models = build_building_models(xyz, cid, pid, prims, model_roofs.flat_dtm(), footprints=footprints)
    by_id = {m.building_id: m for m in models}
    assert sorted(by_id) == [0, 1, 2, 3]
    assert by_id[0].status == "ok"
    assert by_id[1].status == "failed" and by_id[1].reason
    assert by_id[2].status == "fallback" and "DTM" in by_id[2].reason and "primitives" in by_id[2].reason
    assert by_id[2].lod == "1.2" and solid_is_closed(by_id[2].surfaces["1.2"])
    assert by_id[3].status == "failed" and "no points" in by_id[3].reason
    assert all(f.building_id == 0 for f in faces)


def test_input_checks(model_roofs):
    with pytest.raises(RoofReconError):
        build_building_models(np.zeros((3, 3)), np.zeros(2), np.zeros(3), [], model_roofs.flat_dtm())
    faces, models = build_building_models(np.zeros((0, 3)), np.zeros(0), np.zeros(0), [], model_roofs.flat_dtm())
    assert faces == [] and models == []


def test_solid_problems_sees_a_flipped_or_open_solid(built):
    from roofrecon.core.models.building_solid import Surface
    surfaces = built[5][0].surfaces["2.2"]
    flipped = [Surface(s.semantic, s.ring[::-1], [h[::-1] for h in s.holes]) for s in surfaces]
    assert solid_problems(flipped) == ["faces point inwards"]
    assert solid_problems(surfaces[1:]) == ["not closed"]


def test_alternating_heights_around_a_vertex_still_give_a_manifold_solid():
    from shapely.geometry import box

    from roofrecon.core.models.building_solid import partition_solid
    from roofrecon.core.models.plan_partition import partition_from_polygons

    # Four squares meeting at (5, 5), heights alternating like a chessboard.
    squares = [box(0, 0, 5, 5), box(5, 0, 10, 5), box(5, 5, 10, 10), box(0, 5, 5, 10)]
    part = partition_from_polygons(squares, [0, 1, 2, 3])
    heights = [lambda xy, z=z: np.full(len(xy), z) for z in (14.0, 14.3, 14.0, 14.3)]
    surfaces, _ = partition_solid(part, [heights[k] for k in part.labels], 10.0)
    assert solid_problems(surfaces) == []


def _closed_solid_of(polygons, zs):
    from roofrecon.core.models.building_solid import partition_solid
    from roofrecon.core.models.plan_partition import partition_from_polygons

    part = partition_from_polygons(polygons, list(range(len(polygons))))
    heights = [lambda xy, z=z: np.full(len(xy), z) for z in zs]
    surfaces, _ = partition_solid(part, [heights[k] for k in part.labels], 0.0)
    return part, solid_problems(surfaces)


def test_a_vertex_a_hair_off_its_own_faces_edge_splits_that_face_and_the_solid_closes():
    from shapely.geometry import Polygon, box

    # A notch from the top whose tip is 1e-7 m above the bottom edge: welding puts the tip on it,
    # on the neighbour below too, so the notched face touches itself there (St Barth lidar, seed 103).
    notched = Polygon([(0, 0), (10, 0), (10, 4), (6, 4), (5, 1e-7), (4, 4), (0, 4)])
    notch = Polygon([(6, 4), (4, 4), (5, 1e-7)])
    below = box(0, -3, 10, 0)
    assert notched.is_valid
    part, problems = _closed_solid_of([notched, notch, below], [5.0, 6.0, 4.0])
    assert problems == []
    halves = sorted(part.face_polygon(f).area for f in range(len(part.labels)) if part.labels[f] == 0)
    assert np.allclose(halves, [18.0, 18.0], atol=1e-5)     # two simple halves, touching at the tip


def test_a_strip_a_hair_wide_between_a_hole_and_its_outline_vanishes_and_the_solid_closes():
    from shapely.geometry import Polygon, box

    # The hole's top edge is 1e-7 m under the outline's: welded, that edge is run both ways by one face.
    ring = Polygon([(0, 0), (10, 0), (10, 6), (0, 6)], [[(3, 2), (3, 6 - 1e-7), (7, 6 - 1e-7), (7, 2)]])
    filler = Polygon([(3, 2), (7, 2), (7, 6 - 1e-7), (3, 6 - 1e-7)])
    above = box(0, 6, 10, 9)
    assert ring.is_valid
    part, problems = _closed_solid_of([ring, filler, above], [5.0, 6.0, 4.0])
    assert problems == []
    outline = [part.face_polygon(f) for f in range(len(part.labels)) if part.labels[f] == 0]
    assert len(outline) == 1 and not outline[0].interiors and abs(outline[0].area - 44.0) < 1e-5


def test_vertices_a_few_micrometres_apart_are_one_vertex_of_the_partition():
    from shapely.geometry import Polygon, box

    # Arcs intersected in local coordinates leave copies of a corner 2-5 um apart (St Barth lidar);
    # kept apart they made slivers that the solid's own welding folded into degenerate triangles.
    left = box(0, 0, 5, 4)
    right = Polygon([(5 + 3e-6, -2e-6), (10, 0), (10, 4), (5 - 1e-6, 4 + 3e-6)])
    part, problems = _closed_solid_of([left, right], [5.0, 6.0])
    assert len(part.xy) == 6
    assert problems == []


def test_a_curved_roof_rising_steeply_at_a_shared_corner_still_gives_a_closed_solid():
    from shapely.geometry import box

    from roofrecon.core.models.building_solid import partition_solid
    from roofrecon.core.models.plan_partition import partition_from_polygons

    # Beside a flat roof at 5 m, a curved one under it along their shared edge that jumps above it
    # 5 um before the corner (5, 4), as a sphere extended past its rim did (synthetic scene 6, raw
    # points): bisection finds the jump, a hair from the corner, and the pieces either side still cross.
    part = partition_from_polygons([box(0, 0, 5, 4), box(5, 0, 10, 4)], [0, 1])

    def flat(xy):
        return np.full(len(xy), 5.0)

    def rim(xy):
        xy = np.asarray(xy).reshape(-1, 2)
        return np.where(xy[:, 1] < 4.0 - 5e-6, 4.97, 5.07) + 0.01 * (xy[:, 0] - 5.0)

    heights = [flat if label == 0 else rim for label in part.labels]
    curved = [f for f, label in enumerate(part.labels) if label == 1]
    surfaces, _ = partition_solid(part, heights, 0.0, curved)
    assert solid_problems(surfaces) == []


def test_curved_roofs_are_extended_past_their_rim_without_a_jump():
    from roofrecon.core.models.building_model import primitive_height
    from roofrecon.core.primitives.types import CYLINDER, SPHERE, RoofPrimitive

    sphere = RoofPrimitive(0, 0, SPHERE, 3, {"center": np.array([0.0, 0.0, 10.0]), "radius": 5.0}, 100, 0.05)
    cylinder = RoofPrimitive(1, 0, CYLINDER, 2, {"axis_point": np.array([0.0, 0.0, 10.0]),
                                                 "axis_dir": np.array([1.0, 0.0, 0.0]), "radius": 5.0,
                                                 "t_min": -10.0, "t_max": 10.0}, 100, 0.05)
    d = np.linspace(4.9, 5.2, 3001)                     # across the rim, 0.1 mm apart
    for prim, xy in ((sphere, np.column_stack([d, np.zeros_like(d)])), (cylinder, np.column_stack([np.zeros_like(d), d]))):
        z = primitive_height(prim, xy)
        assert np.all(np.isfinite(z))
        assert np.abs(np.diff(z)).max() < 0.01          # was a 0.22 m step at the rim
        assert z[0] == pytest.approx(10.0 + np.sqrt(25.0 - 4.9 ** 2))


def test_cancel_stops_the_run(model_roofs):
    from roofrecon.core.errors import Canceled
    from roofrecon.core.progress import Progress

    xyz, cid, pid, prims, _ = model_roofs.scene(names=("gable", "hip"))
    calls = []
    progress = Progress(report=calls.append, is_canceled=lambda: len(calls) >= 2)
    with pytest.raises(Canceled):
        build_building_models(xyz, cid, pid, prims, model_roofs.flat_dtm(), progress=progress)


def test_given_outlines_become_the_footprints(model_roofs):
    from shapely.geometry import box

    from roofrecon.core.models.building_model import outlines_by_building

    xyz, cid, pid, prims, _ = model_roofs.scene(names=("gable", "hip"))
    outlines = [box(-0.2, -0.2, 12.2, 8.2), box(25.0, 0.0, 39.0, 10.0), box(100, 100, 108, 106)]
    footprints = outlines_by_building(xyz[:, :2], cid, outlines)
    assert sorted(footprints) == [0, 1, 2]
    assert footprints[0].equals(outlines[0]) and footprints[2].equals(outlines[2])
    faces, models = build_building_models(xyz, cid, pid, prims, model_roofs.flat_dtm(), footprints=footprints)
    by_id = {m.building_id: m for m in models}
    assert by_id[0].status == "ok" and by_id[0].footprint.equals(outlines[0])
    assert solid_problems(by_id[1].surfaces["2.2"]) == []
    assert by_id[2].status == "failed" and "no points" in by_id[2].reason


def test_newell_normal_of_a_sliver_at_map_coordinates_is_its_own():
    """A sliver roof triangle (three almost collinear vertices, as ear clipping leaves on a straight
    edge) at UTM coordinates: the normal stays perpendicular to its edges (it was rounding noise)."""
    from roofrecon.core.models.building_solid import newell_normal

    tri = np.array([[478231.99419798306, 3638021.7304546605, 131.47098686617625],  # from a generated scene
                    [478231.99419798306, 3638024.9909243714, 130.5645163022354],
                    [478231.99419798306, 3638024.4761133646, 130.70764323323763]])
    n = newell_normal(tri)
    edges = np.diff(np.vstack([tri, tri[:1]]), axis=0)
    assert np.allclose(edges @ n, 0.0, atol=1e-6)
    offset = tri[0]
    # the same triangle at the origin gives the same normal
    assert np.allclose(np.abs(newell_normal(tri - offset)), np.abs(n), atol=1e-6)


def test_roof_face_areas_are_those_of_their_triangles(built):
    """Face areas come from the surfaces' Newell vectors (holes subtracting), not a triangulation."""
    from roofrecon.core.models.building_solid import Surface, surface_triangles, surfaces_area_m2

    def triangulated(surfaces):
        tri = np.concatenate([surface_triangles(s) for s in surfaces])
        return 0.5 * np.linalg.norm(np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]), axis=1).sum()

    for m in built[5]:
        roofs = [s for s in m.surfaces["2.2"] if s.semantic == ROOF]
        assert surfaces_area_m2(roofs) == pytest.approx(triangulated(roofs), rel=1e-9)
    # a sloped 10 x 10 m square with a 2 x 2 m hole, at map coordinates
    ring = np.array([[0, 0, 0], [10, 0, 0], [10, 10, 5], [0, 10, 5]], float) + [478000, 3638000, 100]
    hole = np.array([[4, 4, 2], [4, 6, 3], [6, 6, 3], [6, 4, 2]], float) + [478000, 3638000, 100]
    assert surfaces_area_m2([Surface(ROOF, ring, [hole])]) == pytest.approx(96.0 * np.hypot(1, 0.5), rel=1e-9)


def test_a_courtyard_needs_the_ground_seen_in_it(model_roofs):
    """The 6 x 6 m hole of the courtyard roof is kept when the cloud holds points of no building in
    it (ground, a tree), and roofed over when nothing is seen there (a void of the matching); a cloud
    of building points only keeps every hole, as before."""
    xyz, cid, pid, prims, _ = model_roofs.scene(names=("courtyard",), noise_m=0.05)
    g = np.mgrid[7.25:13:0.5, 7.25:13:0.5].reshape(2, -1).T
    yard = np.column_stack([g, np.full(len(g), model_roofs.GROUND_Z + 0.1)])   # ground seen in the yard
    street = yard + [30.0, 0.0, 0.0]                                   # ground elsewhere only
    tree = yard[::3] + [0.0, 0.0, 6.0]                                 # a tree's crown in the yard
    holes = {}
    for name, extra in (("buildings only", np.zeros((0, 3))), ("yard", yard), ("street", street),
                        ("tree", tree)):
        none = np.full(len(extra), -1, np.int32)
        _, models = build_building_models(np.concatenate([xyz, extra]), np.concatenate([cid, none]),
                                          np.concatenate([pid, none]), prims, model_roofs.flat_dtm())
        fp = models[0].footprint
        holes[name] = sum(Polygon(r).area for r in fp.interiors)
        assert models[0].status == "ok" and solid_is_closed(models[0].surfaces["2.2"])
    assert holes["yard"] == pytest.approx(36.0, rel=0.25)
    assert holes["buildings only"] == holes["tree"] == holes["yard"]
    assert holes["street"] == 0.0


def test_points_of_no_building_in_a_box_are_those_a_plain_mask_finds():
    """The grid-bucketed look-up gives exactly the points of no building inside a building's box,
    edges included, also at the far edge of the cloud and when the cloud spans more cells than fit."""
    from roofrecon.core.models.building_model import points_by_building, points_of_no_building

    rng = np.random.default_rng(5)
    xy = np.round(rng.uniform(0.0, 3000.0, (20000, 2)), 1) + [478000.0, 3638000.0]   # rounded: points on box edges
    xy[:4] = [[478000.0, 3638000.0], [481000.0, 3641000.0], [481000.0, 3638000.0], [478000.0, 3641000.0]]
    xyz = np.column_stack([xy, rng.uniform(0.0, 10.0, len(xy))])
    cid = np.where(rng.random(len(xy)) < 0.3, rng.integers(0, 50, len(xy)), -1)
    near = points_of_no_building(xyz, cid)
    boxes = [xy[cid == b] for b in range(50)] + [xy[:1], xy[1:2], xy[:2], xy[[2, 3]] + [[-0.05, 0.0], [0.0, -7.3]]]
    for pts in boxes:
        lo, hi = pts.min(axis=0), pts.max(axis=0)
        mask = (cid < 0) & np.all((xy >= lo) & (xy <= hi), axis=1)
        got = near(pts)
        assert len(got) == mask.sum()
        np.testing.assert_array_equal(np.unique(got, axis=0), np.unique(xy[mask], axis=0))
    assert points_of_no_building(xyz, np.zeros(len(xy), int))(xy) is None
    groups = points_by_building(cid)
    assert sorted(groups) == sorted(set(cid[cid >= 0].tolist()))
    for b, idx in groups.items():
        np.testing.assert_array_equal(idx, np.flatnonzero(cid == b))


@pytest.mark.parametrize("footprint", [box(0, 0, 12, 8), Polygon([(0, 0), (12, 0), (12, 8), (0, 8)],
                                                                  [[(3, 3), (5, 3), (5, 5), (3, 5)]])])
def test_level_footprint_is_extruded_as_the_general_solid_would_build_it(footprint, monkeypatch):
    from roofrecon.core.models import building_solid
    from roofrecon.core.models.plan_partition import partition_from_polygons

    part = partition_from_polygons([footprint], [0])
    heights = [lambda xy: np.full(len(xy), 7.5)]
    fast, fast_owner = building_solid.partition_solid(part, heights, 1.0)
    monkeypatch.setattr(building_solid, "_prism", lambda *a: None)
    slow, slow_owner = building_solid.partition_solid(part, heights, 1.0)
    assert fast_owner == slow_owner
    assert [s.semantic for s in fast] == [s.semantic for s in slow]
    for a, b in zip(fast, slow):
        np.testing.assert_array_equal(a.ring, b.ring)
        assert len(a.holes) == len(b.holes)
        for h, g in zip(a.holes, b.holes):
            np.testing.assert_array_equal(h, g)
    assert solid_is_closed(fast) and solid_volume_m3(fast) > 0


@pytest.mark.parametrize("slope_deg", [50.0, 65.0])
def test_a_plane_steeper_than_the_wall_slope_is_a_wall_for_the_models_as_for_ransac(slope_deg, model_roofs):
    """The models stage took planes up to 75 degrees as roofs, RANSAC fits them up to 58: one limit."""
    from roofrecon.core.primitives.parameters import RansacParameters
    from roofrecon.core.primitives.types import PLANE, RoofPrimitive
    from roofrecon.core.thresholds import WALL_SLOPE_DEG

    assert RansacParameters().max_slope_deg == WALL_SLOPE_DEG
    g = np.mgrid[0:8:0.5, 0:10:0.5].reshape(2, -1).T + 0.25
    t = np.tan(np.radians(slope_deg))
    xyz = np.column_stack([g, 5.0 + t * g[:, 0]])
    normal = np.array([-t, 0.0, 1.0]) / np.hypot(t, 1.0)
    prim = RoofPrimitive(7, 0, PLANE, 1, {"normal": normal, "d": float(-normal @ xyz[0])}, len(xyz), 0.0,
                         slope_deg=slope_deg, azimuth_deg=270.0)
    _, (model,) = build_building_models(xyz, np.zeros(len(xyz), int), np.full(len(xyz), 7), [prim],
                                          model_roofs.flat_dtm())
    if slope_deg < WALL_SLOPE_DEG:
        assert model.lod == "2.2", model.reason
    else:
        assert model.lod != "2.2" and "no usable roof primitives" in model.reason
