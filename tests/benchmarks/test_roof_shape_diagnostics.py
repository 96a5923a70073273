"""The curved-roof diagnostics: a vault's points fit a cylinder better than planes, a gable's the reverse."""
from __future__ import annotations

import numpy as np

from roofrecon.core.primitives.parameters import RansacParameters


def _roof(kind, rng, noise_m=0.05):
    """A 12 x 20 m roof at 6 points per m2: a half-cylinder vault (radius 6 m) or a 35-degree gable."""
    xy = rng.uniform((-6, -10), (6, 10), (1440, 2))
    if kind == "vault":
        z = np.sqrt(np.maximum(36.0 - xy[:, 0] ** 2, 0.0))
    else:
        z = np.tan(np.radians(35)) * (6.0 - np.abs(xy[:, 0]))
    return np.column_stack([xy, 10.0 + z + rng.normal(0, noise_m, len(xy))])


def test_a_vault_fits_a_cylinder_and_a_gable_fits_planes(bench_module):
    diagnostics = bench_module("roof_shape_diagnostics")
    rng = np.random.default_rng(3)
    params = RansacParameters(distance_threshold_m=0.2, sigma_dis_m=0.1, max_plane_mse_m2=0.01)
    vault = diagnostics.roof_row(_roof("vault", rng), np.full(1440, 2), params)
    gable = diagnostics.roof_row(_roof("gable", rng), np.ones(1440, np.uint8), params)
    assert vault["called_curved"] == 1.0 and gable["called_curved"] == 0.0
    assert 11.0 < vault["width_m"] < 13.0 and 19.0 < vault["length_m"] < 21.0
    # a cylinder takes the vault at about the noise; planes facet it at a larger error or leave points
    assert vault["cylinder"][0] < 0.1 and vault["cylinder"][1] > 0.9
    assert vault["planes"][0] > vault["cylinder"][0] or vault["planes"][1] < 0.9
    # two planes take the gable at the noise
    assert gable["planes"][2] == 2 and gable["planes"][0] < 0.1 and gable["planes"][1] > 0.9
