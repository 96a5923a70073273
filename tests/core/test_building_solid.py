"""Watertight shells: the strict closed-shell check of mesh tools (vertices welded at 1 mm, every
edge in exactly two faces, once each way) on hand-made shells, the model roofs, a synthetic scene
through the whole pipeline and the real lidar, for every LoD and as OBJ, CityJSON and GeoPackage
store them (issue 23 item 7)."""
from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from shapely.geometry import Polygon, box

from roofrecon.core.io.model_export import cityjson_document, solid_multipolygon, write_cityjson
from roofrecon.core.models.building_model import build_building_models, model_triangles
from roofrecon.core.models.building_solid import (ROOF, WALL, Surface, partition_solid, solid_problems,
                                                 surface_triangles, watertight)
from roofrecon.core.models.plan_partition import partition_from_polygons
from roofrecon.core.models.shell_check import WELD_M, conform_rings, shell_check

SLIVER_M = 0.0006     # a plan edge shorter than the weld (a 1 km synthetic tile had one of 0.64 mm)


def _cube(x0=0.0, size=1.0):
    """Six outward quads of an axis-aligned cube, counter-clockwise seen from outside."""
    c = np.array([[0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0], [0, 0, 1], [1, 0, 1], [1, 1, 1], [0, 1, 1]],
                 float) * size + [x0, 0, 0]
    quads = [[0, 3, 2, 1], [4, 5, 6, 7], [0, 1, 5, 4], [1, 2, 6, 5], [2, 3, 7, 6], [3, 0, 4, 7]]
    return [Surface(WALL, c[q]) for q in quads]


def _solid_of(polygons, zs, ground_z=0.0):
    part = partition_from_polygons(polygons, list(range(len(polygons))))
    heights = [lambda xy, z=z: np.full(len(xy), z) for z in zs]
    return partition_solid(part, [heights[k] for k in part.labels], ground_z)[0]


def _cityjson_shells(doc):
    """{(object, lod): rings} of a CityJSON document, its vertices back in metres."""
    v = np.asarray(doc["vertices"], float) * doc["transform"]["scale"] + doc["transform"]["translate"]
    return {(name, g["lod"]): [v[r] for surface in g["boundaries"][0] for r in surface]
            for name, obj in doc["CityObjects"].items() for g in obj["geometry"]}


def assert_watertight(models, context="", lods=("1.2", "1.3", "2.2")):
    """Every solid of `lods` passes the strict check as surfaces (the GeoPackage polygons are their
    rings), as triangles (OBJ) and as the CityJSON's millimetre vertices."""
    bad, solids = [], 0
    for m in models:
        for lod in set(lods) & set(m.surfaces):
            solids += 1
            for form, faces in (("surfaces", m.surfaces[lod]), ("OBJ", model_triangles(m, lod)),
                                ("GeoPackage", [np.asarray(r.coords)[:-1] for p in solid_multipolygon(m, lod).geoms
                                                for r in [p.exterior, *p.interiors]])):
                check = shell_check(faces)
                if not check.closed:
                    bad.append((m.building_id, lod, form, check.problems()))
    shells = {k: rings for k, rings in _cityjson_shells(cityjson_document(models)).items() if k[1] in lods}
    assert len(shells) == solids                       # none left out of the CityJSON
    for (name, lod), rings in shells.items():
        check = shell_check(rings)
        if not check.closed:
            bad.append((name, lod, "CityJSON", check.problems()))
    assert bad == [], f"{context}: {len(bad)} shells fail the strict check: {bad[:5]}"


# -- the check itself -------------------------------------------------------------------------------

def test_a_cube_is_closed_and_a_missing_or_flipped_face_is_not():
    assert shell_check(_cube()).closed
    open_ = shell_check(_cube()[:-1])
    assert not open_.closed and open_.open_edges == 4 and open_.t_junctions == 0
    flipped = _cube()
    flipped[0] = Surface(WALL, flipped[0].ring[::-1])
    assert shell_check(flipped).misoriented_edges == 4


def test_a_top_split_in_two_over_unsplit_walls_is_two_t_junctions():
    faces = _cube(size=2.0)
    top = faces[1].ring
    mid = (top[0] + top[1]) / 2, (top[2] + top[3]) / 2
    faces[1:2] = [Surface(ROOF, np.array([top[0], mid[0], mid[1], top[3]])),
                  Surface(ROOF, np.array([mid[0], top[1], top[2], mid[1]]))]
    check = shell_check(faces)
    assert check.t_junctions == 2 and check.open_edges == 6 and not check.closed
    # The repair cuts the two walls' top edges at the split and keeps them planar and valid.
    repaired, owner = watertight(faces, list(range(len(faces))))
    assert shell_check(repaired).closed and solid_problems(repaired) == []
    assert owner == list(range(len(faces))) and sum(len(s.ring) == 5 for s in repaired) == 2


def test_vertices_within_the_weld_are_one_and_farther_ones_are_not():
    for offset_m, closed in ((0.5 * WELD_M, True), (2.0 * WELD_M, False)):
        faces = _cube()
        faces[1] = Surface(WALL, faces[1].ring + [offset_m, 0.0, 0.0])
        assert shell_check(faces).closed == closed, offset_m


def test_two_cubes_sharing_an_edge_are_non_manifold():
    other = [Surface(WALL, s.ring + [1.0, 1.0, 0.0]) for s in _cube()]
    assert shell_check(_cube() + other).non_manifold_edges == 1


def test_conform_rings_inserts_a_neighbours_vertex_in_order_and_keeps_the_plane():
    edge = np.array([[0, 0, 0], [4, 0, 0], [4, 0, 1], [0, 0, 1]], float)
    other = np.array([[3, 0, 0.0004], [1, 0, 0], [2, -1, 0]], float)    # two corners on edge's first side
    out = conform_rings([edge, other])
    assert np.allclose(out[0][:, 0], [0, 1, 3, 4, 4, 0]) and np.allclose(out[1], other)
    assert np.abs(out[0][:, 1]).max() == 0.0            # still in the plane y = 0


# -- solids ---------------------------------------------------------------------------------------

def test_a_concave_flat_roof_is_triangulated_without_new_boundary_vertices():
    # A roof outline from a synthetic scene: the Delaunay of its corners misses two of its edges,
    # and midpoints put there (conforming Delaunay) were T-junctions of the OBJ with the walls.
    outline = Polygon([(9.78, 1.95), (9.31, 1.95), (9.47, 1.48), (8.85, 1.47), (7.41, 22.2), (2.02, 22.2),
                       (0.48, 21.74), (0.41, 15.58), (1.19, 8.17), (0.83, 7.84), (9.58, 0.33)])
    surfaces = _solid_of([outline], [6.0])
    assert shell_check(surfaces).closed
    triangles = np.concatenate([surface_triangles(s) for s in surfaces])
    assert shell_check(triangles).closed, shell_check(triangles).problems()


@pytest.mark.parametrize("order", [(0, 1, 2), (0, 2, 1)])
def test_a_face_narrower_than_the_weld_leaves_no_non_manifold_edge(order):
    # Three steps, the middle one SLIVER_M wide: welded at 1 mm its walls fold onto a line, and its
    # edges were used by four faces (1 km tile, building 31).
    faces = [box(0, 0, 5, 4), box(5, 0, 5 + SLIVER_M, 4), box(5 + SLIVER_M, 0, 10, 4)]
    zs = [5.0, 5.5, 6.0]
    surfaces = _solid_of([faces[k] for k in order], [zs[k] for k in order])
    assert shell_check(surfaces).closed, shell_check(surfaces).problems()
    assert solid_problems(surfaces) == []


@pytest.fixture(scope="module")
def roof_models(model_roofs):
    xyz, cid, pid, prims, truth = model_roofs.scene(noise_m=0.05)
    _, models = build_building_models(xyz, cid, pid, prims, model_roofs.flat_dtm())
    assert len(models) == len(truth) and all(m.status == "ok" for m in models)
    return models


def test_model_roofs_are_watertight_and_valid_at_every_lod_in_every_format(roof_models):
    assert_watertight(roof_models, "model roofs")
    assert all(solid_problems(s) == [] for m in roof_models for s in m.surfaces.values())


def _assert_cjval(cjval, path):
    report = cjval(path)
    assert report.valid and not report.warnings, (report.errors, report.warnings)


def test_the_watertight_model_roofs_pass_the_official_cityjson_validator(roof_models, cjval, tmp_path):
    _assert_cjval(cjval, write_cityjson(str(tmp_path / "roofs.city.json"), roof_models))


# -- real scenes ------------------------------------------------------------------------------------

@pytest.fixture(scope="module")
def synthetic_models():
    from roofrecon.core.pipeline import PipelineConfig, reconstruct_buildings
    from roofrecon.core.synthetic.scene import generate_scene

    scene = generate_scene(seed=0, size_m=300.0)
    return reconstruct_buildings(scene.cloud, scene.building_mask, PipelineConfig(seed=0)).models


@pytest.mark.slow
def test_every_lod22_solid_of_a_300_m_synthetic_scene_is_watertight(synthetic_models, tmp_path):
    assert sum(m.lod == "2.2" for m in synthetic_models) >= 30
    assert_watertight(synthetic_models, "300 m synthetic scene", lods=("2.2",))


@pytest.mark.slow
def test_the_300_m_scene_passes_the_official_cityjson_validator(synthetic_models, cjval, tmp_path):
    _assert_cjval(cjval, write_cityjson(str(tmp_path / "scene.city.json"), synthetic_models))


LIDAR = ("ign_lidarhd_rgb/870000_6618000.subset.postValidation.laz",
         "ign_st_barth/St_Barth_RGAF09_UTM20N_IGN_1988_SB_subset_100m.laz",
         "ahn_amsterdam/ahn_2386_9702.laz", "ahn_amsterdam/ahn_2397_9705.laz")


@pytest.fixture(scope="module")
def lidar_models(shared_data, bench_module):
    """laz -> its models, built as the models benchmark builds them (class-6 clusters, RANSAC)."""
    from roofrecon.core.io.point_cloud_io import read_point_cloud
    from roofrecon.core.primitives.fitting import fit_roof_primitives
    from roofrecon.core.primitives.noise_level import parameters_for_cloud
    from roofrecon.core.primitives.parameters import RansacParameters

    bench, built = bench_module("bench_models"), {}

    def models_of(laz):
        if not (shared_data / laz).is_file():
            pytest.skip(f"{laz} is not in ../shared/data")
        if laz not in built:
            cloud = read_point_cloud(str(shared_data / laz), require_crs=False)
            dtm, cid = bench._lidar_inputs(cloud)
            shape = np.ones(len(cloud), np.uint8)
            params, _ = parameters_for_cloud(RansacParameters(), cloud.xyz, cid, shape, 101)
            pid, prims = fit_roof_primitives(cloud.xyz, cid, shape, cloud.rgb, params=params, seed=101)
            built[laz] = build_building_models(cloud.xyz, cid, pid, prims, dtm)[1]
        return built[laz]
    return models_of


LIDAR_IDS = [Path(p).parent.name + "/" + Path(p).stem[:12] for p in LIDAR]


@pytest.mark.slow
@pytest.mark.parametrize("laz", LIDAR, ids=LIDAR_IDS)
def test_every_solid_of_the_real_lidar_is_watertight(lidar_models, laz):
    models = lidar_models(laz)
    assert any(m.lod == "2.2" for m in models)
    assert_watertight(models, laz)


@pytest.mark.slow
@pytest.mark.parametrize("laz", LIDAR, ids=LIDAR_IDS)
def test_the_real_lidar_models_pass_the_official_cityjson_validator(lidar_models, laz, cjval, tmp_path):
    _assert_cjval(cjval, write_cityjson(str(tmp_path / "lidar.city.json"), lidar_models(laz)))
