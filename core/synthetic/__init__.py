"""Synthetic satellite-like scenes with truth: the demo, test data and a source of training roofs.

`layout` places buildings, `buildings` makes their footprints and roofs, `ground` the terrain,
trees and cars, `satellite_noise` the stereo-matching artefacts, `scene` puts them together.
Not a stage: it feeds the stages and their tests.
"""
