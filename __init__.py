"""RoofRecon QGIS plugin: 3D building models from satellite-image point clouds."""


def classFactory(iface):  # noqa: N802 (QGIS API name)
    from .plugin import RoofReconPlugin
    return RoofReconPlugin(iface)
