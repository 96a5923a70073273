"""Files in and out of the method: point clouds (LAS/LAZ/COPC, PLY, XYZ), outputs written
all-or-nothing (`files`), and building models as CityJSON 2.0 and OBJ (`model_export`).
Not a stage: every stage may use it.
"""
