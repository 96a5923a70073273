"""Physical limits shared by several stages, named once (a stage may not import a later one, so
they sit at the top of core/)."""
from __future__ import annotations

# A plane steeper than this is a wall (or a roof edge smeared down by the stereo matching), not a
# roof: RANSAC's planes (RansacParameters.max_slope_deg), the noise estimate's plane hypotheses and
# the primitives the models stage takes as roofs. The synthesis trains roofs up to 50 degrees.
WALL_SLOPE_DEG = 58.0

# A roof plane flatter than this is a flat roof (label 0), steeper a sloped one (label 1): the truth of
# the synthetic scenes and the label a fitted plane gives its points. Built flat roofs drain at 1-3
# degrees; the gentlest pitched roofs (sheds, low gables) are 8 degrees and more.
FLAT_ROOF_MAX_SLOPE_DEG = 5.0

__all__ = ["FLAT_ROOF_MAX_SLOPE_DEG", "WALL_SLOPE_DEG"]
