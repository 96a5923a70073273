"""The roof shape model as shipped: network weights (.pt) and a JSON of what they expect."""
from __future__ import annotations

import json
import os
from dataclasses import dataclass, field
from typing import Any, Dict, Optional

from ..errors import RoofReconError
from ..io.files import atomic_output
from ..point_cloud import ROOF_SHAPES
from . import features as F

FORMAT_VERSION = 1
SHIPPED_MODEL = os.path.join(os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__)))),
                             "models", "roof_shape.pt")


@dataclass
class RoofShapeModel:
    net: Any                      # network.RoofShapeNet, in eval mode
    metadata: Dict[str, Any] = field(default_factory=dict)

    @property
    def points_per_sample(self) -> int:
        return int(self.metadata.get("points_per_sample", 512))

    @property
    def thinning_cell_m(self) -> float:
        """Plan cell of the density the network was trained at (models before it: the default, which
        they classify better at too)."""
        return float(self.metadata.get("normalisation", {}).get("thinning_cell_m", F.THINNING_CELL_M))


def model_metadata(width: int, points_per_sample: int, extra: Optional[Dict[str, Any]] = None) -> Dict[str, Any]:
    """What a weights file must say about itself so inference can refuse what it cannot use."""
    meta = {
        "format_version": FORMAT_VERSION,
        "classes": list(ROOF_SHAPES),
        "input_features": list(F.FEATURE_NAMES),
        "normalisation": {"xyz": "centred on the sample (xy mean, z median), divided by xyz_scale_m",
                          "xyz_scale_m": F.XYZ_SCALE_M, "thinning_cell_m": F.THINNING_CELL_M,
                          "thinning_min_points": F.THINNING_MIN_POINTS,
                          "thinning": "the highest point per thinning_cell_m cell in plan before everything else, "
                                      "finer cells (down to half) for clusters that would keep fewer than "
                                      "thinning_min_points",
                          "normals": "upward unit, k-NN PCA",
                          "k_small": F.K_SMALL, "k_large": F.K_LARGE, "dilation": F.DILATION,
                          "rgb": "[0, 1], zero with rgb_present = 0 when the cloud has no colour"},
        "network": {"name": "RoofShapeNet", "width": int(width)},
        "points_per_sample": int(points_per_sample),
    }
    meta.update(extra or {})
    return meta


def save_roof_shape_model(model: RoofShapeModel, path: str, metadata: Optional[Dict[str, Any]] = None) -> None:
    """Write `path` (.pt state dict) and the JSON beside it (same name, .json)."""
    import torch

    meta = dict(model.metadata)
    meta.update(metadata or {})
    meta["format_version"] = FORMAT_VERSION
    with atomic_output(path) as tmp:
        torch.save(model.net.state_dict(), tmp)
    with atomic_output(os.path.splitext(path)[0] + ".json") as tmp:
        with open(tmp, "w", encoding="utf-8") as fh:
            json.dump(meta, fh, indent=2, sort_keys=True)


def load_roof_shape_model(path: Optional[str] = None) -> RoofShapeModel:
    """The model in `path` (None: the shipped models/roof_shape.pt), checked against its JSON."""
    from .network import RoofShapeNet

    path = path or SHIPPED_MODEL
    meta_path = os.path.splitext(path)[0] + ".json"
    if not os.path.isfile(path):
        raise RoofReconError(f"Roof shape model not found: {path}")
    if not os.path.isfile(meta_path):
        raise RoofReconError(f"Roof shape model {path} has no description file {meta_path}")
    try:
        with open(meta_path, encoding="utf-8") as fh:
            meta = json.load(fh)
    except (OSError, ValueError) as exc:
        raise RoofReconError(f"Roof shape model description {meta_path} is unreadable: {exc}") from exc
    version = meta.get("format_version") if isinstance(meta, dict) else None
    if version != FORMAT_VERSION:
        raise RoofReconError(f"Roof shape model {path} has format version {version}; this RoofRecon "
                             f"reads version {FORMAT_VERSION}: retrain it with 'Train roof shape model'")
    if list(meta.get("input_features", [])) != list(F.FEATURE_NAMES):
        raise RoofReconError(f"Roof shape model {path} expects other input features: {meta.get('input_features')}")
    net = RoofShapeNet(width=int(meta.get("network", {}).get("width", 32)))
    state = read_weights(path)
    try:
        net.load_state_dict(state)
    except (RuntimeError, KeyError) as exc:
        raise RoofReconError(f"Roof shape weights {path} do not match the network: {exc}") from exc
    net.eval()
    return RoofShapeModel(net, meta)


def read_weights(path: str) -> Dict[str, Any]:
    """The state dict in `path`, read as data only: a weights file is a pickle, and an ordinary
    unpickler runs whatever code the file names. torch's weights-only unpickler (1.13 and later)
    builds tensors and plain containers and refuses everything else."""
    import pickle

    import torch

    try:
        state = torch.load(path, map_location="cpu", weights_only=True)
    except pickle.UnpicklingError as exc:
        raise RoofReconError(f"Roof shape weights {path} hold more than tensors (objects or code), so they "
                             f"were refused unread; use a file written by 'Train roof shape model': {exc}") from exc
    except Exception as exc:  # torch raises many types for truncated or foreign files
        raise RoofReconError(f"Roof shape weights {path} are corrupt or not a weights file: {exc}") from exc
    if not isinstance(state, dict) or not all(isinstance(v, torch.Tensor) for v in state.values()):
        raise RoofReconError(f"Roof shape weights {path} are not a state dict of tensors")
    return state

