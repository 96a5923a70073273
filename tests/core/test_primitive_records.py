"""Primitive records (layer fields / JSON) round-trip, and the least-squares refit from labelled points."""
from __future__ import annotations

import numpy as np
import pytest

from roofrecon.core.primitives.records import primitive_from_record, primitive_record, refit_primitives


def test_records_round_trip_with_json_or_flat_fields(model_roofs):
    _, _, _, prims, _ = model_roofs.scene(names=("gable", "vault", "dome"))
    for p in prims:
        rec = primitive_record(p)
        for r in (rec, {k: v for k, v in rec.items() if k != "params"}):
            q = primitive_from_record(r)
            assert q.kind == p.kind and q.primitive_id == p.primitive_id and q.building_id == p.building_id
            for key, value in p.params.items():
                np.testing.assert_allclose(q.params[key], value)
    assert primitive_from_record({"primitive_id": 1, "building_id": 0, "kind": "plane"}) is None
    assert primitive_from_record({"name": "x"}) is None


def test_refit_recovers_planes_cylinders_spheres(model_roofs):
    xyz, cid, pid, prims, _ = model_roofs.scene(names=("hip", "vault", "dome"), noise_m=0.05)
    shape = np.array([{p.primitive_id: p.roof_shape for p in prims}[i] for i in pid], np.uint8)
    fitted = {p.primitive_id: p for p in refit_primitives(xyz, cid, pid, shape)}
    assert sorted(fitted) == sorted(p.primitive_id for p in prims)
    for p in prims:
        q = fitted[p.primitive_id]
        assert q.kind == p.kind and q.building_id == p.building_id
        assert q.rmse_m < 0.08
        if p.kind == "sphere" or p.kind == "cylinder":
            assert q.params["radius"] == pytest.approx(p.params["radius"], abs=0.1)
