"""Roof shape segmentation (paper sections 3.2-3.3): a per-point classifier into flat, sloped,
cylindrical and spherical, trained on synthesized roofs.

torch is imported lazily inside the functions that need it, so the rest of the plugin loads without it.
"""
from __future__ import annotations

from .inference import segment_roof_shapes
from .model_file import RoofShapeModel, load_roof_shape_model, save_roof_shape_model
from .synthesis import RoofSynthesisSpec, synthesize_training_roofs
from .training import train_roof_shape_model

__all__ = ["RoofShapeModel", "RoofSynthesisSpec", "load_roof_shape_model", "save_roof_shape_model", "segment_roof_shapes",
           "synthesize_training_roofs", "train_roof_shape_model"]
