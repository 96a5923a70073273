"""Errors the method raises; the Processing layer turns them into QgsProcessingException."""
from __future__ import annotations


class RoofReconError(ValueError):
    """Bad input or an impossible request, with a message meant for the user."""


class Canceled(RoofReconError):
    """The user canceled the run."""

    def __init__(self, message: str = "Canceled by the user"):
        super().__init__(message)
