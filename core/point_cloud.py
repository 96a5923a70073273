"""The in-memory point cloud every stage reads and writes.

Coordinates stay float64 (real clouds sit at UTM offsets of 10^5 to 10^6 m);
colour is float32 in [0, 1] whatever the file stored; stage results travel as
extra dimensions with the names of STAGE_DIMENSIONS (README, Architecture).
"""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Dict, Optional

import numpy as np

from .errors import RoofReconError

# Extra dimensions the stages add, with their LAS types and "none" values.
CLUSTER_ID = "cluster_id"
ROOF_SHAPE = "roof_shape"
ROOF_SHAPE_PROB = "roof_shape_prob"
PRIMITIVE_ID = "primitive_id"
STAGE_DIMENSIONS = {
    CLUSTER_ID: (np.int32, -1),
    ROOF_SHAPE: (np.uint8, 255),
    ROOF_SHAPE_PROB: (np.float32, 0.0),
    PRIMITIVE_ID: (np.int32, -1),
}

# Roof shape labels of the paper (section 5.3) and their colours in figures.
ROOF_SHAPES = ("flat", "sloped", "cylindrical", "spherical")
SHAPE_NONE = 255

# ASPRS classes used here.
CLASS_UNCLASSIFIED = 1
CLASS_GROUND = 2
CLASS_VEGETATION = 5
CLASS_BUILDING = 6


@dataclass
class PointCloud:
    xyz: np.ndarray                      # (N, 3) float64
    rgb: Optional[np.ndarray] = None     # (N, 3) float32 in [0, 1], or None
    classification: Optional[np.ndarray] = None  # (N,) uint8 ASPRS class
    synthetic: Optional[np.ndarray] = None       # (N,) bool: added by hole filling
    extra: Dict[str, np.ndarray] = field(default_factory=dict)
    crs_wkt: Optional[str] = None

    def __post_init__(self):
        self.xyz = np.ascontiguousarray(self.xyz, dtype=np.float64).reshape(-1, 3)
        n = len(self.xyz)
        if self.rgb is not None:
            self.rgb = np.asarray(self.rgb, dtype=np.float32).reshape(-1, 3)
        if self.classification is None:
            self.classification = np.full(n, CLASS_UNCLASSIFIED, np.uint8)
        else:
            self.classification = np.asarray(self.classification, dtype=np.uint8)
        if self.synthetic is None:
            self.synthetic = np.zeros(n, bool)
        else:
            self.synthetic = np.asarray(self.synthetic, dtype=bool)
        for name, values in list(self.extra.items()):
            self.extra[name] = np.asarray(values)
        for name, values in self._arrays().items():
            if len(values) != n:
                raise RoofReconError(f"Point attribute '{name}' has {len(values)} values for {n} points")

    def __len__(self) -> int:
        return len(self.xyz)

    @property
    def has_rgb(self) -> bool:
        return self.rgb is not None

    def _arrays(self) -> Dict[str, np.ndarray]:
        arrays = {"classification": self.classification, "synthetic": self.synthetic}
        if self.rgb is not None:
            arrays["rgb"] = self.rgb
        arrays.update(self.extra)
        return arrays

    def subset(self, index) -> "PointCloud":
        """The points selected by a boolean mask or an index array, with all their attributes."""
        return PointCloud(
            self.xyz[index],
            None if self.rgb is None else self.rgb[index],
            self.classification[index],
            self.synthetic[index],
            {k: v[index] for k, v in self.extra.items()},
            self.crs_wkt,
        )

    def dimension(self, name: str) -> np.ndarray:
        """A stage dimension, filled with its 'none' value when the cloud does not have it yet."""
        if name in self.extra:
            return self.extra[name]
        dtype, none = STAGE_DIMENSIONS[name]
        return np.full(len(self), none, dtype)

    def with_dimension(self, name: str, values: np.ndarray) -> "PointCloud":
        """A shallow copy with an extra dimension set (typed as STAGE_DIMENSIONS says for stage names)."""
        dtype = STAGE_DIMENSIONS.get(name, (None, None))[0]
        values = np.asarray(values, dtype=dtype)
        if len(values) != len(self):
            raise RoofReconError(f"'{name}' has {len(values)} values for {len(self)} points")
        extra = dict(self.extra)
        extra[name] = values
        return PointCloud(self.xyz, self.rgb, self.classification, self.synthetic, extra, self.crs_wkt)

    @staticmethod
    def concatenate(clouds) -> "PointCloud":
        """Clouds stacked; dimensions missing in some are filled with their none values."""
        clouds = list(clouds)
        if not clouds:
            return PointCloud(np.zeros((0, 3)))
        names = sorted(set().union(*(c.extra for c in clouds)))
        extra = {}
        for name in names:
            parts = []
            for c in clouds:
                if name in c.extra:
                    parts.append(c.extra[name])
                else:
                    dtype, none = STAGE_DIMENSIONS.get(name, (np.float32, 0))
                    parts.append(np.full(len(c), none, dtype))
            extra[name] = np.concatenate(parts)
        rgb = None
        if all(c.rgb is not None for c in clouds):
            rgb = np.concatenate([c.rgb for c in clouds])
        return PointCloud(
            np.concatenate([c.xyz for c in clouds]),
            rgb,
            np.concatenate([c.classification for c in clouds]),
            np.concatenate([c.synthetic for c in clouds]),
            extra,
            clouds[0].crs_wkt,
        )
