"""Stage 5, roof primitives (the paper's section 4): multi-cue hierarchical RANSAC for flat and
sloped roofs, RANSAC for cylinders and spheres, the level-0 clean-up and the region-growing baseline.

In: building points with `cluster_id` and `roof_shape` (`PointCloud`).
Out: `primitive_id` per point and a list of `RoofPrimitive` per building (`types`).
`fitting` is the stage driver; `parameters` holds its thresholds, `noise_level` measures the
roofs' noise they adapt to, `records` turns primitives into flat records (a layer, a JSON sidecar).
"""
