"""RoofRecon's method: pure Python + numpy/scipy/torch/open3d/laspy/rasterio/shapely.

Nothing in this package imports qgis, so every stage runs the same from the
toolbox, the modeler, qgis_process and a plain Python script.
"""
