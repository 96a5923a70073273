"""The pipeline benchmark: stage times from both forms of the Reconstruct log, the previous release
found in the history, and a real qgis_process run giving all six stages."""
from __future__ import annotations

import importlib.util
import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

_PATH = Path(__file__).resolve().parents[2] / "benchmarks" / "bench_pipeline.py"
_SPEC = importlib.util.spec_from_file_location("bench_pipeline", _PATH)
bench_pipeline = importlib.util.module_from_spec(_SPEC)
sys.modules[_SPEC.name] = bench_pipeline
_SPEC.loader.exec_module(bench_pipeline)

SUMMARY = "3 buildings: 3 LoD2.2, 0 fallback, 0 failed; 11 roof faces"
CURRENT_LOG = [(1.0, "Inputs"), (3.0, "Step 1/6: Ground filter and DTM"), (3.5, "0...1005 ground points left out"),
               (4.0, "Step 2/6: Extract building points"), (4.5, "..Step 3/6: Smooth and fill roofs"),
               (5.0, "...40.Step 4/6: Segment roof shapes"), (6.0, "Step 5/6: Fit roof primitives"),
               (7.0, "..50...60...7011 primitives"), (7.5, "Step 6/6: Build 3D models"),
               (9.0, "...80...90.." + SUMMARY), (9.6, SUMMARY), (9.7, "Results")]
BASELINE_LOG = [(2.0, f"Step {k + 1}/6: roofrecon:{alg}") for k, alg in enumerate(
    ("groundfilter", "extractbuildings", "smoothroofs", "segmentroofshapes", "fitprimitives", "buildmodels"))]


def test_stage_times_from_the_current_and_the_older_log():
    rows = bench_pipeline.stage_intervals(CURRENT_LOG, 10.0)
    assert [r[0] for r in rows] == ["read input", "Ground filter and DTM", "Extract building points",
                                    "Smooth and fill roofs", "Segment roof shapes", "Fit roof primitives",
                                    "Build 3D models", "write outputs"]
    seconds = [round(t1 - t0, 3) for _, t0, t1 in rows]
    # the models stage ends at its own summary, not at the one written after the layers
    assert seconds == [3.0, 1.0, 0.5, 0.5, 1.0, 1.5, 1.5, 1.0]

    older = [(t + k, text) for k, (t, text) in enumerate(BASELINE_LOG)] + [(9.0, SUMMARY), (9.2, "Results")]
    rows = bench_pipeline.stage_intervals(older, 9.5)
    assert [r[0] for r in rows][1:-1] == [text.split(": ")[1] for _, text in BASELINE_LOG]
    assert [round(t1 - t0, 3) for _, t0, t1 in rows] == [2.0, 1.0, 1.0, 1.0, 1.0, 1.0, 2.0, 0.5]


def test_table_peaks_gap_and_the_baseline_beside_it():
    samples = [(0.5 * k, (100 + (300 if 4.0 <= 0.5 * k < 4.6 else 0)) * bench_pipeline.MB) for k in range(21)]
    table = bench_pipeline.stage_table(dict(lines=CURRENT_LOG, samples=samples, wall_s=10.0), 1000)
    by_stage = {r["stage"]: r for r in table["rows"]}
    assert by_stage["Extract building points"]["peak_mb"] == 400      # its samples only
    assert by_stage["Ground filter and DTM"]["peak_mb"] == 100
    assert by_stage["Fit roof primitives"]["points_per_s"] == pytest.approx(1000 / 1.5)
    assert table["stages_s"] == pytest.approx(6.0) and table["gap_share"] == pytest.approx(0.4)
    assert table["qgis_start_s"] == 1.0
    table.update(label="current", size_m=70.0, n_points=1000, models="3 buildings", commit="0" * 40, checkout="here",
                 load_before=(1.0, 1.0, 1.0), load_after=(1.0, 1.0, 1.0))
    slower = dict(table, wall_s=20.0, stages_s=12.0,
                  rows=[dict(r, seconds=2 * r["seconds"], points_per_s=r["points_per_s"] / 2) for r in table["rows"]])
    text = bench_pipeline.comparison_markdown(table, slower, "test")
    assert "| Fit roof primitives | 1.5 | 667 | 100 | 3.0 | 333 | 100 | 0.50 |" in text


def _git(repo, *args, date="2026-01-01T12:00:00"):
    env = dict(os.environ, GIT_AUTHOR_DATE=date, GIT_COMMITTER_DATE=date, GIT_AUTHOR_NAME="t",
               GIT_AUTHOR_EMAIL="t@t", GIT_COMMITTER_NAME="t", GIT_COMMITTER_EMAIL="t@t")
    return subprocess.run(["git", "-C", str(repo), *args], env=env, check=True, capture_output=True,
                          text=True).stdout.strip()


def _commit(repo, version, date):
    (repo / "metadata.txt").write_text(f"[general]\nname=RoofRecon\nversion={version}\n")
    (repo / "log").write_text(date)
    _git(repo, "add", ".")
    _git(repo, "commit", "-qm", date, date=date)
    return _git(repo, "rev-parse", "HEAD")


def test_baseline_is_the_last_commit_of_another_version_else_main_before_today(tmp_path):
    subprocess.run(["git", "init", "-q", "-b", "main", str(tmp_path)], check=True)
    yesterday = _commit(tmp_path, "0.1.0", "2020-01-01T10:00:00")
    _commit(tmp_path, "0.1.0", "2099-01-01T10:00:00")      # "today" or later
    sha, why = bench_pipeline.default_baseline(tmp_path)
    assert sha == yesterday and "before" in why

    release = _commit(tmp_path, "0.1.0", "2099-01-02T10:00:00")
    _commit(tmp_path, "0.2.0", "2099-01-03T10:00:00")
    _commit(tmp_path, "0.2.0", "2099-01-04T10:00:00")
    sha, why = bench_pipeline.default_baseline(tmp_path)
    assert sha == release and "0.1.0" in why


def test_quick_run_through_qgis_process_times_six_stages(qgis_process, tmp_path):
    import os
    import pty

    try:  # the benchmark reads qgis_process's log through a pseudo-terminal (a pipe buffers it)
        for fd in pty.openpty():
            os.close(fd)
    except OSError:
        pytest.skip("no pseudo-terminal here (the QGIS 3.40 root mounts no /dev/pts)")
    exe, _ = qgis_process
    out = tmp_path / "out"
    result = subprocess.run([sys.executable, str(_PATH), "--quick", "--size", "70", "--no-baseline",
                             "--out", str(out), "--cache", str(tmp_path / "cache"), "--qgis-process", exe],
                            capture_output=True, text=True, timeout=300)
    assert result.returncode == 0, result.stdout[-3000:] + result.stderr[-3000:]
    current = json.loads((out / "pipeline_bench.json").read_text())["current"]
    assert current["stage_names"] == ["Ground filter and DTM", "Extract building points", "Smooth and fill roofs",
                                      "Segment roof shapes", "Fit roof primitives", "Build 3D models"]
    rows = current["rows"]
    assert [r["stage"] for r in rows[::len(rows) - 1]] == ["read input", "write outputs"]
    for r in rows:
        assert r["seconds"] > 0 and r["points_per_s"] > 0 and r["peak_mb"] > 0, r
    assert 0 < current["stages_s"] < current["wall_s"] and current["peak_mb"] > 0 and current["cpu_s"] > 0
    assert "Build 3D models" in (out / "pipeline_bench.md").read_text()
    # a second run finds the plugin enabled in its profile (qgis_process then exits non-zero)
    home = tmp_path / "cache" / "qgis-home-current"
    bench_pipeline.enable_plugin(exe, bench_pipeline.qgis_env(bench_pipeline.REPO, home))
