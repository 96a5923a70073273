"""Stage 6, building models (the paper's section 4.4): roof boundaries, roof topology, a plan
partition of each building into roof faces, and closed LoD1.2 / LoD1.3 / LoD2.2 solids.

In: building points with `primitive_id`, the primitives, the DTM, optional outlines.
Out: one `BuildingModel` per building (`building_model`, the stage driver), its faces
(`building_solid`) and their triangles (`triangulation`).
"""
