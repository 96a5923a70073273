"""Fuzz suite (issue 23, rows 3-12): bad, hostile or odd inputs to the stage algorithms give a clear
QgsProcessingException (or a valid result), never a traceback, and leave no output behind.

Every test here has 'fuzz' in its name, so `pytest -k fuzz` selects the suite. The stage inputs come from
one tiny synthetic tile run through the stages once per module."""
from __future__ import annotations

import os
import re
import subprocess

import numpy as np
import pytest
from qgis.core import QgsProcessingFeedback

synthetic_scene = pytest.importorskip("roofrecon.core.synthetic.scene")

UTM11N = "EPSG:32611"
FAR_M = 5000.0  # a DTM or mask this far off misses the tile


def run(alg, params, feedback=None):
    import processing
    from qgis.core import QgsProcessingContext, QgsProcessingFeedback, QgsProject

    context = QgsProcessingContext()
    context.setProject(QgsProject.instance())
    return processing.run(f"roofrecon:{alg}", params, context=context, feedback=feedback or QgsProcessingFeedback())


@pytest.fixture(scope="module")
def stages(tmp_path_factory, qgis_processing):
    """The tile's files after each stage: points, mask, ground, dtm, buildings, shapes, fitted, primitives."""
    from qgis.core import QgsApplication

    from roofrecon.core.io.point_cloud_io import write_point_cloud
    from roofrecon.core.raster import write_raster
    from roofrecon.processing.provider import RoofReconProvider

    if QgsApplication.processingRegistry().providerById("roofrecon") is None:
        provider = RoofReconProvider()
        QgsApplication.processingRegistry().addProvider(provider)
        _KEEP.append(provider)
    folder = tmp_path_factory.mktemp("fuzz_tile")
    scene = synthetic_scene.generate_scene(seed=2, size_m=40.0, density_per_m2=3.0)
    f = {"points": write_point_cloud(str(folder / "points.laz"), scene.cloud),
         "mask": write_raster(str(folder / "mask.tif"), scene.building_mask)}
    ground = run("groundfilter", {"POINTS": f["points"], "OUTPUT_POINTS": str(folder / "ground.laz"),
                                  "OUTPUT_DTM": str(folder / "dtm.tif")})
    f.update(ground=ground["OUTPUT_POINTS"], dtm=ground["OUTPUT_DTM"])
    f["buildings"] = run("extractbuildings", {"POINTS": f["ground"], "DTM": f["dtm"], "MASK": f["mask"],
                                              "OUTPUT_POINTS": str(folder / "buildings.laz")})["OUTPUT_POINTS"]
    f["shapes"] = run("segmentroofshapes", {"POINTS": f["buildings"],
                                            "OUTPUT_POINTS": str(folder / "shapes.laz")})["OUTPUT_POINTS"]
    fitted = run("fitprimitives", {"POINTS": f["shapes"], "OUTPUT_POINTS": str(folder / "fitted.laz"),
                                   "PRIMITIVES": str(folder / "primitives.gpkg")})
    f.update(fitted=fitted["OUTPUT_POINTS"], primitives=fitted["PRIMITIVES"])
    f["scene"] = scene
    return f


_KEEP = []


def outputs_of(alg, out):
    """The default output parameters of each stage algorithm, all inside the folder `out`."""
    return {
        "groundfilter": {"OUTPUT_POINTS": str(out / "g.laz"), "OUTPUT_DTM": str(out / "dtm.tif")},
        "extractbuildings": {"OUTPUT_POINTS": str(out / "b.laz"), "FOOTPRINTS": str(out / "fp.gpkg"),
                             "OUTPUT_MASK": str(out / "mask.tif")},
        "smoothroofs": {"OUTPUT_POINTS": str(out / "s.laz")},
        "segmentroofshapes": {"OUTPUT_POINTS": str(out / "r.laz")},
        "fitprimitives": {"OUTPUT_POINTS": str(out / "p.laz"), "PRIMITIVES": str(out / "prim.gpkg")},
        "buildmodels": {"ROOFS": str(out / "roofs.gpkg"), "BUILDINGS": str(out / "solids.gpkg"),
                        "FOOTPRINTS": str(out / "fp.gpkg"), "CITYJSON": str(out / "m.city.json")},
    }[alg]


def inputs_of(alg, f):
    return {
        "groundfilter": {"POINTS": f["points"]},
        "extractbuildings": {"POINTS": f["ground"], "DTM": f["dtm"], "MASK": f["mask"]},
        "smoothroofs": {"POINTS": f["buildings"]},
        "segmentroofshapes": {"POINTS": f["buildings"]},
        "fitprimitives": {"POINTS": f["shapes"]},
        "buildmodels": {"POINTS": f["fitted"], "PRIMITIVES": f["primitives"], "DTM": f["dtm"]},
    }[alg]


def assert_refused(alg, params, phrase, out, feedback=None):
    """A QgsProcessingException matching `phrase`, no traceback in it, nothing left in `out`."""
    from qgis.core import QgsProcessingException

    with pytest.raises(QgsProcessingException) as err:
        run(alg, params, feedback)
    text = str(err.value)
    assert re.search(phrase, text, re.IGNORECASE), text
    assert "Traceback" not in text
    assert os.listdir(out) == [], os.listdir(out)   # no output, no hidden .part file
    return text


# ---- helpers making bad inputs -----------------------------------------------------------------

def cloud_of(path):
    from roofrecon.core.io.point_cloud_io import read_point_cloud
    return read_point_cloud(path)


def rewrite(path, dest, crs_wkt=None, xyz=None):
    """The cloud of `path` written to `dest` with another CRS and/or coordinates."""
    from roofrecon.core.io.point_cloud_io import write_point_cloud
    from roofrecon.core.point_cloud import PointCloud

    c = cloud_of(path)
    return write_point_cloud(str(dest), PointCloud(c.xyz if xyz is None else xyz, c.rgb, c.classification,
                                                   c.synthetic, c.extra, crs_wkt or c.crs_wkt))


def epsg_wkt(code):
    from rasterio.crs import CRS
    return CRS.from_epsg(code).to_wkt()


def las_with_foreign_dims(path, dest, dims):
    """The cloud of `path` as a LAS whose extra dimensions `dims` ({name: (laspy type, values)}) replace
    ours of the same names: another tool's arrays or floats under RoofRecon's names."""
    import laspy
    from laspy.vlrs.known import WktCoordinateSystemVlr

    c = cloud_of(path)
    header = laspy.LasHeader(point_format=6, version="1.4")
    header.offsets, header.scales = np.floor(c.xyz.min(axis=0)), np.full(3, 0.001)
    keep = {k: v for k, v in c.extra.items() if k not in dims}
    for name, values in keep.items():
        header.add_extra_dim(laspy.ExtraBytesParams(name=name, type=values.dtype))
    for name, (kind, _) in dims.items():
        header.add_extra_dim(laspy.ExtraBytesParams(name=name, type=kind))
    header.vlrs.append(WktCoordinateSystemVlr(c.crs_wkt))
    header.global_encoding.wkt = True
    las = laspy.LasData(header)
    las.x, las.y, las.z = c.xyz[:, 0], c.xyz[:, 1], c.xyz[:, 2]
    las.classification = c.classification
    for name, values in keep.items():
        las[name] = values
    for name, (_, values) in dims.items():
        las[name] = values(len(c))
    las.write(str(dest))
    return str(dest)


def shifted_raster(path, dest, dx=FAR_M, crs_wkt=None, zero=False, part=False):
    from affine import Affine

    from roofrecon.core.raster import Raster, read_raster, write_raster

    r = read_raster(path)
    array = np.zeros_like(r.array) if zero else r.array
    if part:  # the west third
        array = array[:, : array.shape[1] // 3]
    return write_raster(str(dest), Raster(array, Affine.translation(dx, 0) * r.transform,
                                          crs_wkt or r.crs_wkt, r.nodata))


def flipped(path, dest, seed, n=4, header_bytes=375):
    """`path` with n random bytes of its LAS header XOR-ed with random values."""
    data = bytearray(open(path, "rb").read())
    rng = np.random.default_rng(seed)
    for pos in rng.integers(0, header_bytes, n):
        data[pos] ^= int(rng.integers(1, 256))
    open(dest, "wb").write(bytes(data))
    return str(dest)


def truncated_ply(path, dest):
    import open3d as o3d

    pcd = o3d.geometry.PointCloud()
    pcd.points = o3d.utility.Vector3dVector(cloud_of(path).xyz)
    o3d.io.write_point_cloud(str(dest), pcd)
    data = open(dest, "rb").read()
    open(dest, "wb").write(data[: len(data) * 2 // 3])
    return str(dest)


def stray_point(path, dest, where):
    from roofrecon.core.io.point_cloud_io import write_point_cloud
    from roofrecon.core.point_cloud import PointCloud

    c = cloud_of(path)
    return write_point_cloud(str(dest), PointCloud(np.vstack([c.xyz, np.r_[where, c.xyz[0, 2]]]),
                                                   crs_wkt=c.crs_wkt))


def readonly_folder():
    """A folder that refuses new files even to root (/sys), or None."""
    import tempfile

    try:
        fd, probe = tempfile.mkstemp(dir="/sys")
    except OSError:
        return "/sys"
    os.close(fd)
    os.unlink(probe)
    return None


# ---- the refused cases -------------------------------------------------------------------------
# (id, algorithm, (files, input folder, output folder) -> parameter overrides, phrase of the message)

REFUSED = [
    # row 4: outputs checked before any work
    ("xyz_output", "groundfilter", lambda f, i, o: {"OUTPUT_POINTS": str(o / "g.xyz")},
     r"OUTPUT_POINTS.*not an allowed file type.*\.laz"),
    ("png_dtm", "groundfilter", lambda f, i, o: {"OUTPUT_DTM": str(o / "dtm.png")},
     r"OUTPUT_DTM.*not an allowed file type.*\.tif"),
    ("no_extension", "smoothroofs", lambda f, i, o: {"OUTPUT_POINTS": str(o / "smoothed")},
     r"OUTPUT_POINTS.*not an allowed file type"),
    ("missing_folder", "groundfilter", lambda f, i, o: {"OUTPUT_DTM": str(o / "nowhere" / "dtm.tif")},
     r"OUTPUT_DTM.*folder .*nowhere does not exist"),
    ("folder_as_output", "segmentroofshapes", lambda f, i, o: {"OUTPUT_POINTS": _folder(i / "folder.laz")},
     r"OUTPUT_POINTS.*is a folder"),
    ("xyz_footprints", "extractbuildings", lambda f, i, o: {"FOOTPRINTS": str(o / "fp.xyz")},
     r"FOOTPRINTS.*not an allowed file type.*\.gpkg"),
    ("missing_folder_primitives", "fitprimitives",
     lambda f, i, o: {"PRIMITIVES": str(o / "nowhere" / "p.gpkg")}, r"PRIMITIVES.*does not exist"),
    ("txt_cityjson", "buildmodels", lambda f, i, o: {"CITYJSON": str(o / "m.txt")},
     r"CITYJSON.*\.city\.json"),
    ("missing_folder_obj", "buildmodels", lambda f, i, o: {"OBJ": str(o / "nowhere" / "m.obj")},
     r"OBJ.*does not exist"),
    ("garbage_model", "segmentroofshapes",
     lambda f, i, o: {"MODEL": _write(i / "m.pt", b"not a model" * 10, i / "m.json", b"{}")},
     r"MODEL: .*format version"),
    ("model_without_json", "segmentroofshapes", lambda f, i, o: {"MODEL": _write(i / "w.pt", b"x")},
     r"MODEL: .*no description file"),
    # rows 8, 9: CRSs not in metres
    ("epsg4326", "groundfilter", lambda f, i, o: {"POINTS": rewrite(f["points"], i / "deg.laz", epsg_wkt(4326))},
     r"EPSG:4326.*geographic.*reproject"),
    ("epsg2230_us_feet", "groundfilter",
     lambda f, i, o: {"POINTS": rewrite(f["points"], i / "ft.laz", epsg_wkt(2230))}, r"EPSG:2230.*feet.*not metres.*reproject"),
    ("crs_parameter_in_degrees", "groundfilter",
     lambda f, i, o: {"POINTS": _xyz(f["points"], i / "p.xyz"), "CRS": "EPSG:4326"}, r"geographic.*reproject"),
    ("feet_in_extractbuildings", "extractbuildings",
     lambda f, i, o: {"POINTS": rewrite(f["ground"], i / "ft.laz", epsg_wkt(2230))}, r"EPSG:2230.*reproject"),
    # row 7: a truncated PLY
    ("truncated_ply", "groundfilter",
     lambda f, i, o: {"POINTS": truncated_ply(f["points"], i / "t.ply"), "CRS": UTM11N}, r"truncated"),
    ("truncated_laz", "groundfilter",
     lambda f, i, o: {"POINTS": _write(i / "t.laz", open(f["points"], "rb").read()[:5000])},
     r"Cannot read|truncated"),
    # row 11: a DTM or mask that misses the points
    ("dtm_5km_away", "extractbuildings", lambda f, i, o: {"DTM": shifted_raster(f["dtm"], i / "far.tif")},
     r"DTM covers .* but the points lie in .*none of them"),
    ("dtm_5km_away_buildmodels", "buildmodels", lambda f, i, o: {"DTM": shifted_raster(f["dtm"], i / "far.tif")},
     r"DTM covers .* but the points lie in"),
    ("mask_5km_away", "extractbuildings", lambda f, i, o: {"MASK": shifted_raster(f["mask"], i / "far.tif")},
     r"building mask covers .* but the points lie in"),
    ("mask_5km_away_groundfilter", "groundfilter",
     lambda f, i, o: {"MASK": shifted_raster(f["mask"], i / "far.tif")}, r"building mask covers"),
    ("mask_other_crs", "extractbuildings",
     lambda f, i, o: {"MASK": shifted_raster(f["mask"], i / "m.tif", 0.0, epsg_wkt(32612))}, r"reproject"),
    ("mask_other_size_other_crs", "groundfilter",
     lambda f, i, o: {"MASK": shifted_raster(f["mask"], i / "m.tif", 0.0, epsg_wkt(32612), part=True)},
     r"reproject"),
    # row 10: no building, said as it is
    ("all_zero_mask", "extractbuildings", lambda f, i, o: {"MASK": shifted_raster(f["mask"], i / "z.tif", 0.0,
                                                                                    zero=True)},
     r"No building points: the mask selects 0 of \d+ points"),
    ("all_clusters_minus_one", "smoothroofs",
     lambda f, i, o: {"POINTS": _no_clusters(f["buildings"], i / "nb.laz")}, r"all \d+ points have cluster_id -1"),
    ("five_points_no_dims", "smoothroofs", lambda f, i, o: {"POINTS": _five_points(i / "five.xyz")},
     r"no cluster_id dimension and none has class 6"),
    ("no_roof_shape", "fitprimitives", lambda f, i, o: {"POINTS": f["buildings"]}, r"no roof_shape dimension"),
    # our dimensions' names with another tool's types
    ("cluster_id_float64", "smoothroofs",
     lambda f, i, o: {"POINTS": las_with_foreign_dims(f["buildings"], i / "d.las", {
         "cluster_id": (np.float64, lambda n: np.linspace(0.0, 1.0, n))})}, r"extra dimension 'cluster_id'.*int32"),
    ("cluster_id_3_floats", "segmentroofshapes",
     lambda f, i, o: {"POINTS": las_with_foreign_dims(f["buildings"], i / "d.las", {
         "cluster_id": ("3f8", lambda n: np.zeros((n, 3)))})}, r"'cluster_id' holding an array of \(3,\)"),
    ("roof_shape_float64", "fitprimitives",
     lambda f, i, o: {"POINTS": las_with_foreign_dims(f["shapes"], i / "d.las", {
         "roof_shape": (np.float64, lambda n: np.full(n, 0.5))})}, r"'roof_shape'.*uint8"),
    ("primitive_id_3_ints", "buildmodels",
     lambda f, i, o: {"POINTS": las_with_foreign_dims(f["fitted"], i / "d.las", {
         "primitive_id": ("3i4", lambda n: np.zeros((n, 3), np.int32))})}, r"'primitive_id' holding an array"),
]


def _write(path, data, meta_path=None, meta=None):
    open(path, "wb").write(data)
    if meta_path is not None:
        open(meta_path, "wb").write(meta)
    return str(path)


def _folder(path):
    path.mkdir()
    return str(path)


def _xyz(path, dest):
    np.savetxt(dest, cloud_of(path).xyz, fmt="%.3f")
    return str(dest)


def _five_points(dest):
    np.savetxt(dest, np.c_[np.arange(5.0) + 478000, np.arange(5.0) + 3638000, np.arange(5.0)], fmt="%.3f")
    return str(dest)


def _no_clusters(path, dest):
    from roofrecon.core.io.point_cloud_io import write_point_cloud

    c = cloud_of(path)
    return write_point_cloud(str(dest), c.with_dimension("cluster_id", np.full(len(c), -1)))


@pytest.mark.parametrize("case, alg, change, phrase", REFUSED, ids=[c[0] for c in REFUSED])
def test_fuzz_refused_with_a_clear_message(stages, tmp_path, case, alg, change, phrase):
    inp, out = tmp_path / "in", tmp_path / "out"
    inp.mkdir()
    out.mkdir()
    params = {**inputs_of(alg, stages), **outputs_of(alg, out)}
    params.update(change(stages, inp, out))
    assert_refused(alg, params, phrase, out)


def test_fuzz_readonly_output_folder_is_named(stages, tmp_path):
    folder = readonly_folder()
    if folder is None:
        pytest.skip("no folder here refuses new files")
    out = tmp_path / "out"
    out.mkdir()
    params = {**inputs_of("groundfilter", stages), **outputs_of("groundfilter", out),
              "OUTPUT_POINTS": os.path.join(folder, "g.laz")}
    text = assert_refused("groundfilter", params, r"OUTPUT_POINTS.*cannot write in the output folder /sys", out)
    assert ".part" not in text


# ---- cases with a valid result ------------------------------------------------------------------

class Warnings(QgsProcessingFeedback):
    """A real feedback that keeps the warnings it is given (and cancels once the progress reaches cancel_at)."""

    def __init__(self, cancel_at=None):
        super().__init__()
        self.cancel_at = cancel_at
        self.warnings = []

    def pushWarning(self, text):  # noqa: N802 (QGIS API)
        self.warnings.append(text)
        super().pushWarning(text)

    def setProgress(self, value):  # noqa: N802 (QGIS API)
        super().setProgress(value)
        if self.cancel_at is not None and value >= self.cancel_at:
            self.cancel()


@pytest.mark.parametrize("where", [(0.0, 0.0), (FAR_M * 4, 0.0)], ids=["at_origin", "20km_away"])
def test_fuzz_stray_point_is_dropped_with_a_count(stages, tmp_path, where):
    """Row 6: one stray point made a DTM of 20003 x 20002 cells; it is dropped and counted."""
    from roofrecon.core.raster import read_raster

    xyz = cloud_of(stages["points"]).xyz
    points = stray_point(stages["points"], tmp_path / "stray.laz", xyz[0, :2] + np.asarray(where)
                         if where[0] else np.asarray(where))
    feedback = Warnings()
    result = run("groundfilter", {"POINTS": points, "OUTPUT_POINTS": str(tmp_path / "g.laz"),
                                  "OUTPUT_DTM": str(tmp_path / "dtm.tif")}, feedback)
    dtm = read_raster(result["OUTPUT_DTM"])
    assert dtm.array.size < 2 * read_raster(stages["dtm"]).array.size
    assert any("1 stray points" in w for w in feedback.warnings), feedback.warnings


def test_fuzz_all_ground_says_no_building_above_the_dtm(stages, tmp_path):
    """Row 10: a cloud with nothing above the DTM gives valid empty outputs and says why, with numbers."""
    from roofrecon.core.raster import read_raster

    c = cloud_of(stages["ground"])
    flat = rewrite(stages["ground"], tmp_path / "flat.laz",
                   xyz=np.c_[c.xyz[:, :2], read_raster(stages["dtm"]).sample(c.xyz[:, :2])])
    feedback = Warnings()
    result = run("extractbuildings", {"POINTS": flat, "DTM": stages["dtm"], "OUTPUT_POINTS": str(tmp_path / "b.laz")},
                 feedback)
    assert np.all(cloud_of(result["OUTPUT_POINTS"]).extra["cluster_id"] == -1)
    assert any(re.search(r"No building found above the DTM: 0 of \d+ points are at least 2.0 m", w)
               for w in feedback.warnings), feedback.warnings


def test_fuzz_mask_of_another_size_covering_a_third(stages, tmp_path):
    """A mask of another size that covers part of the tile: a valid result, with a warning."""
    mask = shifted_raster(stages["mask"], tmp_path / "part.tif", 0.0, part=True)
    feedback = Warnings()
    result = run("extractbuildings", {"POINTS": stages["ground"], "DTM": stages["dtm"], "MASK": mask,
                                      "OUTPUT_POINTS": str(tmp_path / "b.laz")}, feedback)
    assert os.path.exists(result["OUTPUT_POINTS"])
    assert any("covers only" in w for w in feedback.warnings), feedback.warnings


@pytest.mark.parametrize("seed", range(8))
def test_fuzz_laz_header_byte_flips(stages, tmp_path, seed):
    """Random bytes of the LAZ header changed: a clear refusal or a valid result, never a traceback."""
    from qgis.core import QgsProcessingException

    out = tmp_path / "out"
    out.mkdir()
    points = flipped(stages["points"], tmp_path / "flipped.laz", seed)
    params = {"POINTS": points, "CRS": UTM11N, **outputs_of("groundfilter", out)}
    try:
        result = run("groundfilter", params)
    except QgsProcessingException as exc:
        assert "Traceback" not in str(exc) and "flipped.laz" in str(exc), str(exc)
        assert os.listdir(out) == []
    else:
        assert os.path.exists(result["OUTPUT_DTM"]) and os.path.exists(result["OUTPUT_POINTS"])


# ---- row 3: all or nothing -----------------------------------------------------------------------

@pytest.mark.parametrize("alg", ["groundfilter", "buildmodels"])
def test_fuzz_cancel_late_leaves_no_output(stages, tmp_path, alg):
    """Canceled once the work is done but before the outputs are written: the old code wrote them all
    and reported success; now nothing is left and the message says so."""
    out = tmp_path / "out"
    out.mkdir()
    params = {**inputs_of(alg, stages), **outputs_of(alg, out)}
    assert_refused(alg, params, r"Canceled: no output was written", out, Warnings(cancel_at=90))


class CancelAfterWriting(QgsProcessingFeedback):
    """Cancels at the summary buildmodels logs once its layers are written."""

    def pushInfo(self, text):  # noqa: N802 (QGIS API)
        super().pushInfo(text)
        if "roof faces" in text:
            self.cancel()


def test_fuzz_cancel_after_layers_written_restores_the_old_ones(stages, tmp_path):
    """Layers QGIS writes in place are removed on a cancel, and the files they replaced come back."""
    out = tmp_path / "out"
    out.mkdir()
    params = {**inputs_of("buildmodels", stages), **outputs_of("buildmodels", out)}
    old = out / "roofs.gpkg"
    old.write_bytes(b"the roofs of an earlier run")
    from qgis.core import QgsProcessingException

    with pytest.raises(QgsProcessingException, match="Canceled: no output was written"):
        run("buildmodels", params, CancelAfterWriting())
    assert sorted(os.listdir(out)) == ["roofs.gpkg"]
    assert old.read_bytes() == b"the roofs of an earlier run"


# ---- through qgis_process: no traceback on stderr -----------------------------------------------

QGIS_PROCESS_CASES = [
    ("xyz_output", lambda f, i, o: [f"POINTS={f['points']}", f"OUTPUT_POINTS={o / 'g.xyz'}",
                                    f"OUTPUT_DTM={o / 'dtm.tif'}"], r"not an allowed file type"),
    ("epsg4326", lambda f, i, o: [f"POINTS={rewrite(f['points'], i / 'deg.laz', epsg_wkt(4326))}",
                                  f"OUTPUT_POINTS={o / 'g.laz'}", f"OUTPUT_DTM={o / 'dtm.tif'}"], r"geographic"),
    ("truncated_ply", lambda f, i, o: [f"POINTS={truncated_ply(f['points'], i / 't.ply')}", f"CRS={UTM11N}",
                                       f"OUTPUT_POINTS={o / 'g.laz'}", f"OUTPUT_DTM={o / 'dtm.tif'}"], r"truncated"),
    ("missing_folder", lambda f, i, o: [f"POINTS={f['points']}", f"OUTPUT_POINTS={o / 'no' / 'g.laz'}",
                                        f"OUTPUT_DTM={o / 'dtm.tif'}"], r"does not exist"),
]


@pytest.mark.parametrize("case, change, phrase", QGIS_PROCESS_CASES, ids=[c[0] for c in QGIS_PROCESS_CASES])
def test_fuzz_qgis_process_no_traceback(stages, qgis_process, tmp_path, case, change, phrase):
    exe, env = qgis_process
    inp, out = tmp_path / "in", tmp_path / "out"
    inp.mkdir()
    out.mkdir()
    proc = subprocess.run([exe, "run", "roofrecon:groundfilter", "--", *change(stages, inp, out)], env=env,
                          capture_output=True, text=True, timeout=300)
    assert proc.returncode != 0
    assert "Traceback" not in proc.stderr and "Traceback" not in proc.stdout, proc.stderr[-2000:]
    assert re.search(phrase, proc.stdout + proc.stderr, re.IGNORECASE), (proc.stdout + proc.stderr)[-2000:]
    assert os.listdir(out) == []
