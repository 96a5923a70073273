"""The roof shape network, its training loop and its weights file."""
from __future__ import annotations

import json
import os

import numpy as np
import pytest

torch = pytest.importorskip("torch")

from roofrecon.core.errors import RoofReconError  # noqa: E402
from roofrecon.core.roof_shape import (  # noqa: E402
    RoofSynthesisSpec, load_roof_shape_model, save_roof_shape_model, synthesize_training_roofs,
    train_roof_shape_model)
from roofrecon.core.roof_shape import features as F  # noqa: E402
from roofrecon.core.roof_shape.model_file import SHIPPED_MODEL  # noqa: E402
from roofrecon.core.roof_shape.network import FoldedRoofShapeNet, RoofShapeNet, count_parameters  # noqa: E402


def _sample(n=300, seed=0):
    rng = np.random.default_rng(seed)
    xyz = np.column_stack([rng.uniform(0, 15, (n, 2)), rng.normal(0, 0.2, n)])
    sf = F.sample_features(xyz, None, F.cluster_neighbourhoods(xyz))
    return xyz, sf


def test_per_point_output_follows_the_points_when_they_are_shuffled():
    torch.manual_seed(0)
    net = RoofShapeNet().eval()
    _, sf = _sample()
    perm = np.random.default_rng(1).permutation(len(sf.features))
    inverse = np.argsort(perm)

    def run(feats, knn, dil):
        with torch.no_grad():
            return net(torch.from_numpy(feats)[None], torch.from_numpy(knn)[None], torch.from_numpy(dil)[None])[0]

    out = run(sf.features, sf.knn, sf.knn_dilated).numpy()
    shuffled = run(sf.features[perm], inverse[sf.knn[perm]], inverse[sf.knn_dilated[perm]]).numpy()
    np.testing.assert_allclose(shuffled, out[perm], atol=1e-5)
    assert count_parameters(net) < 1_000_000


def test_folded_network_gives_the_module_logits():
    model = load_roof_shape_model()
    net = model.net.eval()
    with torch.no_grad():  # batch norm statistics away from (0, 1), so a wrong fold shows
        for m in net.modules():
            if isinstance(m, torch.nn.BatchNorm1d):
                m.running_mean.add_(0.3)
                m.running_var.mul_(2.0)
    rng = np.random.default_rng(2)
    for b, n in ((1, 37), (3, 200)):
        feats = torch.from_numpy(rng.normal(0, 0.5, (b, n, F.N_FEATURES)).astype(np.float32))
        knn = torch.from_numpy(rng.integers(0, n, (b, n, F.K_SMALL)))
        dil = torch.from_numpy(rng.integers(0, n, (b, n, F.K_LARGE // F.DILATION)))
        with torch.no_grad():
            expected = net(feats, knn, dil).numpy()
        for onednn in (True, False):  # and the plain torch path, for builds without oneDNN
            with torch.backends.mkldnn.flags(enabled=onednn):
                folded = FoldedRoofShapeNet(net)
            assert folded.mkldnn == (onednn and torch.backends.mkldnn.is_available())
            got = folded(feats, knn, dil).numpy()
            assert got.shape == (b, n, 4) and np.abs(expected).max() > 0.1, np.abs(expected).max()
            np.testing.assert_allclose(got, expected, atol=1e-4 * np.abs(expected).max())


def test_features_keep_slope_whatever_the_sample_size():
    rng = np.random.default_rng(4)
    for half in (5.0, 30.0):
        n = int(16 * half * half)
        xy = rng.uniform(-half, half, (n, 2))
        xyz = np.column_stack([xy, 0.5 * xy[:, 0]])  # 26.6 degrees
        sf = F.sample_features(xyz, None, F.cluster_neighbourhoods(xyz))
        dz_dx = np.polyfit(sf.features[:, 0], sf.features[:, 2], 1)[0]
        assert dz_dx == pytest.approx(0.5, abs=1e-6)
        assert np.median(sf.features[:, 5]) == pytest.approx(np.cos(np.arctan(0.5)), abs=1e-3)


def test_closed_form_normals_match_lapack_and_isotropic_neighbourhoods_point_up():
    rng = np.random.default_rng(7)
    rot = np.linalg.qr(rng.normal(size=(500, 3, 3)))[0]
    pts = rng.normal(size=(500, 24, 3)) * rng.uniform(0.05, 3.0, (500, 1, 3)) @ rot
    pts -= pts.mean(axis=1, keepdims=True)
    cov = np.matmul(pts.transpose(0, 2, 1), pts)
    values, vectors = np.linalg.eigh(cov)
    expected = vectors[:, :, 0]
    lam, got = F.smallest_eigenpairs(cov)
    np.testing.assert_allclose(lam, values[:, 0], atol=1e-9 * np.abs(values).max())
    np.testing.assert_allclose(np.linalg.norm(got, axis=1), 1.0, atol=1e-9)
    assert np.abs(np.abs(np.einsum("ni,ni->n", got, expected)) - 1.0).max() < 1e-6
    flat = np.diag([4.0, 1.0, 0.0])[None]
    sphere = np.eye(3)[None] * 2.0
    np.testing.assert_allclose(np.abs(F.smallest_eigenpairs(np.concatenate([flat, sphere]))[1]),
                               [[0, 0, 1], [0, 0, 1]], atol=1e-12)


def test_cluster_normals_and_sample_neighbours_match_brute_force(monkeypatch):
    rng = np.random.default_rng(9)
    xy = rng.uniform(0, 12, (400, 2))
    xyz = np.column_stack([xy, 0.4 * xy[:, 0] + 0.1 * xy[:, 1] ** 1.5 + rng.normal(0, 0.1, 400)]) + 5e5
    monkeypatch.setattr(F, "CHUNK", 150)  # chunks as on million-point clusters, with a short last one
    nbhd = F.cluster_neighbourhoods(xyz)
    local = xyz - xyz.mean(axis=0)
    order = np.argsort(((local[:, None] - local[None]) ** 2).sum(-1), axis=1, kind="stable")
    np.testing.assert_array_equal(nbhd.knn, order[:, :F.K_LARGE])
    for k, got in ((F.K_SMALL, nbhd.normals_small), (F.K_LARGE, nbhd.normals_large)):
        nb = local[order[:, :k]] - local[order[:, :k]].mean(axis=1, keepdims=True)
        normal = np.linalg.eigh(np.matmul(nb.transpose(0, 2, 1), nb))[1][:, :, 0]
        normal *= np.sign(normal[:, 2:3])
        np.testing.assert_allclose(got, normal, atol=1e-9)
    sample = np.sort(rng.choice(400, 150, replace=False))
    sf = F.sample_features(xyz, None, nbhd, sample)
    inside = np.isin(order[sample, :F.K_SMALL], sample)
    np.testing.assert_array_equal(sample[sf.knn][inside], order[sample, :F.K_SMALL][inside])
    np.testing.assert_array_equal(sf.knn[~inside], np.nonzero(~inside)[0])  # outside: the point itself


def test_thinning_keeps_one_point_per_plan_cell():
    rng = np.random.default_rng(8)
    xy = rng.uniform(0, 20, (4000, 2))
    xyz = np.column_stack([xy, rng.normal(0, 2.0, 4000)])   # heights scattered: still one per cell
    keep, owner = F.thinning_cells(xyz, 0.7)
    cells = np.floor((xy - xy.min(axis=0)) / 0.7).astype(int)
    np.testing.assert_array_equal(cells[keep[owner]], cells)          # every point's own cell's point
    assert len(np.unique(cells[keep], axis=0)) == len(keep)           # no cell twice
    assert len(keep) == len(np.unique(cells, axis=0))                 # no occupied cell lost
    assert np.all(np.diff(keep) > 0)
    np.testing.assert_array_equal(F.thin_to_density(xyz, 0.0), np.arange(4000))
    # A house-sized roof keeps enough points for its shape: finer cells, never coarser ones.
    small = xyz[(xy[:, 0] < 8) & (xy[:, 1] < 8)]
    kept = F.thin_to_density(small, 0.7, min_points=300)
    assert len(F.thin_to_density(small, 0.7, min_points=1)) < len(kept) <= len(small)
    assert len(kept) >= min(300, len(F.thin_to_density(small, 0.35, min_points=1)))


def test_tiny_training_reduces_the_loss_and_round_trips_through_its_file(tmp_path):
    train = synthesize_training_roofs(24, seed=3, points_per_roof=128)
    val = synthesize_training_roofs(6, seed=4, points_per_roof=128)
    model, history = train_roof_shape_model(train, val, epochs=4, batch_size=8, seed=0, width=16,
                                            points_per_sample=128)
    assert len(history) == 4
    assert history[-1]["loss"] < history[0]["loss"]
    path = str(tmp_path / "m.pt")
    save_roof_shape_model(model, path, {"training_data": {"description": "test"}})
    meta = json.load(open(str(tmp_path / "m.json")))
    assert meta["classes"] == ["flat", "sloped", "cylindrical", "spherical"]
    assert meta["input_features"] == list(F.FEATURE_NAMES) and meta["format_version"] == 1
    assert meta["normalisation"]["thinning_cell_m"] == F.THINNING_CELL_M
    again = load_roof_shape_model(path)
    _, sf = _sample()
    args = [torch.from_numpy(a)[None] for a in (sf.features, sf.knn, sf.knn_dilated)]
    with torch.no_grad():
        np.testing.assert_allclose(model.net(*args).numpy(), again.net(*args).numpy(), atol=1e-6)


def test_a_model_trained_on_synthesized_roofs_says_in_its_json_what_they_were_drawn_from(tmp_path):
    spec = RoofSynthesisSpec(steep_pitch_deg=(15.0, 45.0))
    train = synthesize_training_roofs(8, seed=3, points_per_roof=64, spec=spec)
    model, _ = train_roof_shape_model(train, [], epochs=1, batch_size=8, seed=0, width=8,
                                      points_per_sample=64, synthesis_spec=spec)
    path = str(tmp_path / "m.pt")
    save_roof_shape_model(model, path)
    meta = json.load(open(str(tmp_path / "m.json")))
    assert meta["synthesis_spec"] == spec.as_dict()
    assert meta["synthesis_spec"]["steep_pitch_deg"] == [15.0, 45.0]
    assert load_roof_shape_model(path).metadata["synthesis_spec"]["low_pitch_deg"] == [6.0, 15.0]


def test_weight_averaging_is_the_mean_of_the_last_epochs_with_batchnorm_statistics_recomputed():
    from roofrecon.core.roof_shape.training import average_weights

    torch.manual_seed(0)
    nets = [RoofShapeNet(width=16) for _ in range(3)]
    avg = None
    for n, net in enumerate(nets):
        avg = average_weights(avg, n, net)
    for k, v in nets[0].state_dict().items():
        if v.is_floating_point() and "running_" not in k:
            mean = sum(net.state_dict()[k] for net in nets) / 3
            torch.testing.assert_close(avg[k], mean)

    train = synthesize_training_roofs(24, seed=3, points_per_roof=128)
    val = synthesize_training_roofs(6, seed=4, points_per_roof=128)
    model, history = train_roof_shape_model(train, val, epochs=3, batch_size=8, seed=0, width=16,
                                            points_per_sample=128, average_last=2)
    assert history[-1]["averaged_epochs"] == 2 and model.metadata["training"]["averaged_epochs"] == 2
    norms = [m for m in model.net.modules() if isinstance(m, torch.nn.BatchNorm1d)]
    assert norms and all(m.momentum == 0.1 for m in norms)  # the training momentum is back
    # recomputed over the roofs: neither the reset values nor non-finite
    assert all(torch.isfinite(m.running_var).all() for m in norms)
    assert any(not torch.allclose(m.running_mean, torch.zeros_like(m.running_mean)) for m in norms)
    assert 0.0 <= history[-1]["val_accuracy"] <= 1.0
    # without validation roofs the average is scored on the training roofs, as the epochs are
    model, _ = train_roof_shape_model(train, [], epochs=2, batch_size=8, seed=0, width=16, points_per_sample=128,
                                      average_last=2)
    assert 0.0 <= model.metadata["training"]["best_val_accuracy"] <= 1.0


def test_bad_weight_files_give_clear_errors(tmp_path):
    with pytest.raises(RoofReconError, match="not found"):
        load_roof_shape_model(str(tmp_path / "missing.pt"))
    meta = json.load(open(os.path.splitext(SHIPPED_MODEL)[0] + ".json"))
    corrupt = tmp_path / "corrupt.pt"
    corrupt.write_bytes(b"not a torch file")
    json.dump(meta, open(str(tmp_path / "corrupt.json"), "w"))
    with pytest.raises(RoofReconError, match="corrupt"):
        load_roof_shape_model(str(corrupt))
    old = tmp_path / "old.pt"
    old.write_bytes(open(SHIPPED_MODEL, "rb").read())
    json.dump(dict(meta, format_version=0), open(str(tmp_path / "old.json"), "w"))
    with pytest.raises(RoofReconError, match="format version"):
        load_roof_shape_model(str(old))


class _FileMaker:
    """A pickle payload: unpickling it opens (so creates) a file, as a hostile model file could run anything."""

    def __init__(self, path):
        self.path = path

    def __reduce__(self):
        return open, (self.path, "w")


def test_a_weights_file_that_holds_code_is_refused_unrun(tmp_path):
    marker = tmp_path / "payload_ran"
    evil = tmp_path / "evil.pt"
    state = dict(load_roof_shape_model().net.state_dict())
    state["extra"] = _FileMaker(str(marker))
    torch.save(state, str(evil))
    json.dump(json.load(open(os.path.splitext(SHIPPED_MODEL)[0] + ".json")), open(str(tmp_path / "evil.json"), "w"))
    with pytest.raises(RoofReconError, match="refused"):
        load_roof_shape_model(str(evil))
    assert not marker.exists()
    torch.load(str(evil), map_location="cpu", weights_only=False)   # the payload is real: a plain load runs it
    assert marker.exists()


def test_shipped_weights_are_small_and_load():
    assert os.path.getsize(SHIPPED_MODEL) < 10 * 1024 * 1024
    model = load_roof_shape_model()
    assert model.metadata["training_data"]["source"] == "realistic"
    assert "command" in model.metadata
