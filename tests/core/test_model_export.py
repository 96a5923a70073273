"""CityJSON 2.0 and OBJ exports: valid to the official validator (cjval), closed after quantisation,
faithful to the models."""
from __future__ import annotations

import copy
import json
from pathlib import Path

import numpy as np
import pytest

from roofrecon.core.models.building_model import build_building_models
from roofrecon.core.io.model_export import cityjson_document, epsg_of, solid_multipolygon, write_cityjson, write_obj

WKT_2154 = ('PROJCS["RGF93 v1 / Lambert-93",GEOGCS["RGF93 v1",DATUM["Reseau_Geodesique_Francais_1993_v1",'
            'SPHEROID["GRS 1980",6378137,298.257222101]],PRIMEM["Greenwich",0],UNIT["degree",0.0174532925199433]],'
            'PROJECTION["Lambert_Conformal_Conic_2SP"],PARAMETER["latitude_of_origin",46.5],'
            'PARAMETER["central_meridian",3],PARAMETER["standard_parallel_1",49],PARAMETER["standard_parallel_2",44],'
            'PARAMETER["false_easting",700000],PARAMETER["false_northing",6600000],UNIT["metre",1],'
            'AUTHORITY["EPSG","2154"]]')


@pytest.fixture(scope="module")
def models(model_roofs):
    mr = model_roofs
    xyz, cid, pid, prims, _ = mr.scene(names=("gable", "vault", "stepped_flat"))
    xyz = xyz + [651000.0, 6862000.0, 0.0]
    for p in prims:  # move the primitives with the points
        if "d" in p.params:
            p.params["d"] = p.params["d"] - np.asarray(p.params["normal"]) @ [651000.0, 6862000.0, 0.0]
        if "axis_point" in p.params:
            p.params["axis_point"] = p.params["axis_point"] + [651000.0, 6862000.0, 0.0]
    dtm = mr.flat_dtm(bounds=(650980.0, 6861980.0, 651080.0, 6862060.0))
    _, models = build_building_models(xyz, cid, pid, prims, dtm)
    return models


def _edges_pair_up(boundaries):
    edges = {}
    for surface in boundaries:
        for ring in surface:
            for a, b in zip(ring, ring[1:] + ring[:1]):
                edges[(a, b)] = edges.get((a, b), 0) + 1
    return all(c == 1 and edges.get((b, a)) == 1 for (a, b), c in edges.items())


def test_cityjson_is_valid_and_closed(models, tmp_path):
    from roofrecon.core.models.building_solid import solid_problems

    assert all(m.status == "ok" for m in models)
    assert all(solid_problems(s) == [] for m in models for s in m.surfaces.values())  # at map offsets
    path = write_cityjson(str(tmp_path / "b.city.json"), models, WKT_2154)
    doc = json.loads(Path(path).read_text())
    assert doc["version"] == "2.0"  # cjval would check a "1.1" file as valid CityJSON 1.1
    assert np.asarray(doc["vertices"]).dtype.kind == "i"  # quantised, as "transform" says
    assert doc["metadata"]["referenceSystem"] == "https://www.opengis.net/def/crs/EPSG/0/2154"
    assert len(doc["CityObjects"]) == len(models)
    for obj in doc["CityObjects"].values():
        assert [g["lod"] for g in obj["geometry"]] == ["1.2", "1.3", "2.2"]
        for g in obj["geometry"]:
            assert _edges_pair_up(g["boundaries"][0])
            types = [s["type"] for s in g["semantics"]["surfaces"]]
            assert set(types) == {"RoofSurface", "WallSurface", "GroundSurface"}
    # Vertices decode back to the models' coordinates (mm precision).
    v = np.asarray(doc["vertices"]) * doc["transform"]["scale"] + doc["transform"]["translate"]
    ring = models[0].surfaces["2.2"][0].ring
    assert np.min(np.linalg.norm(v[:, None, :] - ring[None], axis=2), axis=0).max() < 1e-3


def test_cityjson_passes_the_official_validator(models, cjval, tmp_path):
    report = cjval(write_cityjson(str(tmp_path / "b.city.json"), models, WKT_2154))
    assert report.valid and report.warnings == [], report


def _index_out_of_range(doc, building):
    building["geometry"][0]["boundaries"][0][0][0][0] = len(doc["vertices"]) + 5


def _no_type(doc, building):
    del building["type"]


def _one_semantic_value_short(doc, building):
    building["geometry"][0]["semantics"]["values"][0].pop()


def _crs_not_a_url(doc, building):
    doc["metadata"]["referenceSystem"] = "EPSG:2154"


def _unused_vertex(doc, building):
    doc["vertices"].append([-1, -1, -1])


@pytest.mark.parametrize("fault,check", [(_index_out_of_range, "wrong_vertex_index"), (_no_type, "schema"),
                                         (_one_semantic_value_short, "semantics_arrays"), (_crs_not_a_url, "schema"),
                                         (_unused_vertex, "unused_vertices")])
def test_the_official_validator_finds_a_broken_file(models, cjval, tmp_path, fault, check):
    """The check above can fail: cjval finds each fault in an otherwise valid document (an unused
    vertex is a warning, the others errors)."""
    doc = cityjson_document(models)
    fault(doc, next(iter(doc["CityObjects"].values())))
    path = tmp_path / "broken.city.json"
    path.write_text(json.dumps(doc))
    report = cjval(path)
    found = report.warnings if check == "unused_vertices" else report.errors
    assert report.valid == (check == "unused_vertices")
    assert any(problem.startswith(check + ":") for problem in found), report


def test_obj_has_a_group_per_building(models, tmp_path):
    path = write_obj(str(tmp_path / "b.obj"), models)
    lines = Path(path).read_text().splitlines()
    groups = [ln for ln in lines if ln.startswith("g ")]
    assert groups == [f"g building_{m.building_id}" for m in models]
    n_v = sum(ln.startswith("v ") for ln in lines)
    faces = np.array([[int(t) for t in ln.split()[1:]] for ln in lines if ln.startswith("f ")])
    assert faces.min() >= 1 and faces.max() == n_v


def test_multipolygon_and_epsg(models):
    mp = solid_multipolygon(models[0])
    assert mp.has_z and len(mp.geoms) == len(models[0].surfaces["2.2"])
    assert epsg_of(WKT_2154) == 2154
    assert epsg_of(None) is None and epsg_of("not a crs") is None
