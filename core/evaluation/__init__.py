"""Stage 7, evaluation (the paper's section 5.4): building models rendered to a DSM and a mask
(`rasterize`), registered to the reference (`alignment`), and scored by 2D / 3D completeness,
correctness, IoU and height error (`metrics`), with an HTML report (`report`) and the ISPRS-style
roof-plane scores of a segmentation (`segmentation_quality`).

In: models or test rasters, and reference DSM / DTM / mask. Out: `ReconstructionScores`.
"""
