"""Stages 1-3, point cloud preparation (the paper's sections 3.1 and 5.2).

In: a point cloud (`PointCloud`), optionally a building mask (`Raster`).
Out: ground classified and a DTM (`ground_filter`), roof points smoothed and holes filled
(`smoothing`), and building points with their `cluster_id` (`extraction`, the stage driver, which
uses `building_points` and `mask_refinement`).
"""
