"""RoofRecon's Processing provider and its algorithms (one module per algorithm)."""
