"""The whole pipeline through qgis_process, stage by stage, beside the previous release (issue 24, items 4-5).

    .venv/bin/python benchmarks/bench_pipeline.py [--size 1000 | --quick] [--seed 0]
        [--baseline REF | --no-baseline] [--scaling [--scaling-sizes 500 707 1000 1414 2000]]
        [--workers N] [--out bench_output] [--cache .cache/bench_pipeline] [--qgis-process PATH]

A synthetic tile (core/synthetic/scene.py, 6 points per m2: 1 km is 6 M points; --quick 200 m) is made
once and cached. `qgis_process run roofrecon:reconstruct` runs it with its defaults and the tile's building
mask, as a user would, in a throw-away QGIS profile. Its log is read through a pseudo-terminal: through a
pipe qgis_process's std::cout is block-buffered, so "Step k/6" lines arrive late (the first one never did).
Each stage lasts from its "Step k/n" line to the next one; "read input" is the process start (QGIS start-up
included) to Step 1, the last stage ends at its "N buildings: ..." line and "write outputs" is from there to
the process exit. Peak memory is the largest summed RSS of qgis_process and its children (the Dask
workers), sampled from /proc every SAMPLE_INTERVAL_S.

The baseline is the same run at --baseline (default: the newest commit whose metadata.txt version differs
from the checkout's, else the commit main was at before today), checked out in a git worktree under the
cache. Its Reconstruct chains the stage algorithms and logs "Step k/6: roofrecon:<algorithm>"; stages are
aligned by their order. --scaling runs the current code once on tiles of 0.25 to 4 km2 and fits the
exponent of time against points (least squares on log-log). Markdown and JSON go to --out.
"""
from __future__ import annotations

import argparse
import datetime
import hashlib
import json
import multiprocessing
import os
import pty
import re
import select
import shutil
import subprocess
import sys
import sysconfig
import tempfile
import threading
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
DEFAULT_SIZE_M = 1000.0
QUICK_SIZE_M = 200.0
SCALING_SIZES_M = (500.0, 707.0, 1000.0, 1414.0, 2000.0)   # 0.25, 0.5, 1, 2 and 4 km2
SAMPLE_INTERVAL_S = 0.1
READ_CHUNK_BYTES = 65536
ALGORITHM = "roofrecon:reconstruct"
STEP_LINE = re.compile(r"Step (\d+)/(\d+): (.+)$")
# the models stage's summary, which ends the last stage (the older Reconstruct logs it after writing its
# layers); matched after the progress dots that may precede it on its line
MODELS_SUMMARY = re.compile(r"\d+ buildings: \d+ LoD2\.2[^;]*")
RESULTS_HEADER = re.compile(r"^Results$")
INPUTS_HEADER = re.compile(r"^Inputs$")     # qgis_process has started QGIS and the plugin, and runs the algorithm
READ_INPUT, WRITE_OUTPUTS = "read input", "write outputs"
MB = 1024.0 * 1024.0


def _roofrecon():
    """The checkout as the package `roofrecon` (as tests/conftest.py links it)."""
    plugins = REPO / ".build" / "plugins"
    plugins.mkdir(parents=True, exist_ok=True)
    if not (plugins / "roofrecon").exists():
        (plugins / "roofrecon").symlink_to(REPO, target_is_directory=True)
    sys.path[:] = [p for p in sys.path if p not in ("", ".") and Path(p).resolve() != REPO]
    if str(plugins) not in sys.path:
        sys.path.insert(0, str(plugins))
    os.environ.setdefault("PROJ_DATA", "/usr/share/proj")


# -- the tile -------------------------------------------------------------------------------------

def scene_files(size_m: float, seed: int, cache: Path) -> dict:
    """{points, mask, n_points, n_buildings} of the synthetic tile, made once per size, seed and
    version of core/synthetic (its sources' hash is in the folder name)."""
    sources = sorted((REPO / "core" / "synthetic").glob("*.py"))
    digest = hashlib.sha1(b"".join(p.read_bytes() for p in sources)).hexdigest()[:10]
    folder = cache / "scenes" / f"scene_{size_m:g}m_seed{seed}_{digest}"
    info = folder / "scene.json"
    if not info.is_file():
        # in a forked child: the generator's gigabytes go back to the system before qgis_process starts
        child = multiprocessing.get_context("fork").Process(target=_make_scene, args=(size_m, seed, folder))
        child.start()
        child.join()
        if child.exitcode != 0 or not info.is_file():
            raise SystemExit(f"could not make the {size_m:g} m tile (exit code {child.exitcode})")
    meta = json.loads(info.read_text())
    return dict(meta, points=str(folder / meta["points"]), mask=str(folder / meta["mask"]))


def _make_scene(size_m: float, seed: int, folder: Path) -> None:
    _roofrecon()
    from roofrecon.core.synthetic.scene import generate_scene, write_scene

    print(f"making a {size_m:g} m synthetic tile (seed {seed}) in {folder}", flush=True)
    scene = generate_scene(seed=seed, size_m=size_m)
    tmp = Path(tempfile.mkdtemp(prefix=folder.name + ".", dir=_mkdir(folder.parent)))
    paths = write_scene(scene, str(tmp))
    meta = dict(size_m=size_m, seed=seed, n_points=len(scene.cloud), n_buildings=len(scene.buildings),
                points=Path(paths["points"]).name, mask=Path(paths["building_mask"]).name)
    (tmp / "scene.json").write_text(json.dumps(meta))
    shutil.rmtree(folder, ignore_errors=True)
    tmp.rename(folder)          # whole or absent: an interrupted run leaves no half tile in the cache


def _mkdir(path: Path) -> Path:
    path.mkdir(parents=True, exist_ok=True)
    return path


# -- qgis_process -----------------------------------------------------------------------------------

def find_qgis_process() -> str:
    exe = shutil.which("qgis_process.bin") or shutil.which("qgis_process")
    for candidate in ("/usr/bin/qgis_process.bin", "/usr/lib/qgis/qgis_process.bin", "/usr/bin/qgis_process"):
        if exe is None and os.path.exists(candidate):
            exe = candidate
    if exe is None:
        raise SystemExit("qgis_process is not installed (apt-get install qgis)")
    return exe


def qgis_env(checkout: Path, home: Path) -> dict:
    """The environment of tests/conftest.py's qgis_process fixture, for the plugin of `checkout`."""
    env = dict(os.environ)
    # pyenv's pythons first in PATH make qgis_process segfault
    env["PATH"] = os.pathsep.join(p for p in env.get("PATH", "").split(os.pathsep) if ".pyenv" not in p)
    env["QGIS_PLUGINPATH"] = str(checkout / ".build" / "plugins")
    env["QT_QPA_PLATFORM"] = "offscreen"
    env.setdefault("PROJ_DATA", "/usr/share/proj")
    # qgis_process embeds the system Python: the venv's pip packages (laspy, lazrs, CSF); an older
    # checkout's plugin does not add them itself
    env["PYTHONPATH"] = sysconfig.get_paths()["purelib"]
    env["HOME"] = str(home)
    env["QGIS_CUSTOM_CONFIG_PATH"] = str(home / "qgis-profile")   # never the user's profile
    env.pop("XDG_DATA_HOME", None)
    return env


def enable_plugin(exe: str, env: dict) -> None:
    result = subprocess.run([exe, "plugins", "enable", "roofrecon"], env=env, capture_output=True, text=True,
                            timeout=300)
    if result.returncode != 0 and "already enabled" not in result.stdout + result.stderr:
        raise SystemExit(f"qgis_process could not enable the plugin:\n{result.stdout}{result.stderr}")


def tree_rss_bytes(root: int) -> int:
    """Summed resident memory of process `root` and all its descendants, from /proc."""
    parent, rss = {}, {}
    for entry in os.listdir("/proc"):
        if not entry.isdigit():
            continue
        try:
            with open(f"/proc/{entry}/stat", "rb") as f:
                fields = f.read().rsplit(b")", 1)[1].split()   # the name may hold spaces and ')'
        except OSError:       # the process ended meanwhile
            continue
        pid = int(entry)
        parent[pid], rss[pid] = int(fields[1]), int(fields[21])
    children = {}
    for pid, ppid in parent.items():
        children.setdefault(ppid, []).append(pid)
    total, todo = 0, [root]
    while todo:
        pid = todo.pop()
        total += rss.get(pid, 0)
        todo += children.get(pid, [])
    return total * os.sysconf("SC_PAGE_SIZE")


def run_logged(command: list, env: dict) -> dict:
    """Run `command` with its stdout on a pseudo-terminal: its lines with arrival times (s from the
    start), the memory samples (s, bytes), the wall and CPU times and the return code."""
    try:
        master, slave = pty.openpty()
    except OSError as exc:   # a root without /dev/pts: a pipe would buffer the log and lose the stage times
        raise SystemExit(f"bench_pipeline needs a pseudo-terminal to time qgis_process's stages ({exc})")
    start = time.monotonic()
    proc = subprocess.Popen(command, env=env, stdin=subprocess.DEVNULL, stdout=slave, stderr=subprocess.PIPE)
    os.close(slave)
    samples, done = [], threading.Event()

    def sample():
        while not done.is_set():
            samples.append((time.monotonic() - start, tree_rss_bytes(proc.pid)))
            done.wait(SAMPLE_INTERVAL_S)

    sampler = threading.Thread(target=sample, daemon=True)
    sampler.start()
    stderr = []
    drain = threading.Thread(target=lambda: stderr.append(proc.stderr.read()), daemon=True)
    drain.start()
    lines, partial = [], b""
    while True:
        ready, _, _ = select.select([master], [], [], SAMPLE_INTERVAL_S)
        if not ready:
            # ended (not reaped: wait4 below), even if a stray child still holds the terminal
            if os.waitid(os.P_PID, proc.pid, os.WEXITED | os.WNOHANG | os.WNOWAIT) is not None:
                break
            continue
        try:
            chunk = os.read(master, READ_CHUNK_BYTES)
        except OSError:       # EIO: every writer of the terminal has closed it
            chunk = b""
        if not chunk:
            break
        now = time.monotonic() - start
        *complete, partial = (partial + chunk).split(b"\n")
        lines += [(now, raw.decode("utf-8", "replace").rstrip("\r")) for raw in complete]
    # wait4: the CPU time of the process and of the children it reaped (the Dask workers), which other
    # users of a shared machine inflate less than the wall
    _, status, usage = os.wait4(proc.pid, 0)
    wall = time.monotonic() - start
    proc.returncode = os.waitstatus_to_exitcode(status)
    done.set()
    sampler.join()
    drain.join(timeout=10)     # a stray child may hold stderr open
    os.close(master)
    if partial:
        lines.append((wall, partial.decode("utf-8", "replace").rstrip("\r")))
    return dict(lines=lines, samples=samples, wall_s=wall, cpu_s=usage.ru_utime + usage.ru_stime,
                returncode=proc.returncode,
                stderr=b"".join(stderr).decode("utf-8", "replace"))


# -- the stage table ------------------------------------------------------------------------------

def stage_intervals(lines: list, wall_s: float) -> list:
    """[(row name, start s, end s)] from a timestamped log: read input, each "Step k/n" stage (the
    current form names the stage, the older one its algorithm), write outputs."""
    steps = []
    for t, text in lines:
        found = STEP_LINE.search(text)
        if found:
            steps.append((t, found.group(3).strip()))
    if not steps:
        raise ValueError("the log has no 'Step k/n:' line: did the pipeline start?")
    last_end = next((t for t, text in lines if t >= steps[-1][0] and MODELS_SUMMARY.search(text)), None)
    if last_end is None:
        last_end = next((t for t, text in lines if t >= steps[-1][0] and RESULTS_HEADER.search(text)), wall_s)
    ends = [t for t, _ in steps[1:]] + [last_end]
    rows = [(READ_INPUT, 0.0, steps[0][0])]
    rows += [(name, t, end) for (t, name), end in zip(steps, ends)]
    rows.append((WRITE_OUTPUTS, last_end, wall_s))
    return rows


def stage_table(run: dict, n_points: int) -> dict:
    """Rows of seconds, points/s and peak MB per stage, and the wall, the sum of the stages and the
    gap between them (wall minus the stages) as a share of the wall."""
    rows = []
    for name, t0, t1 in stage_intervals(run["lines"], run["wall_s"]):
        inside = [b for t, b in run["samples"] if t0 <= t < t1]
        nearest = min(run["samples"], key=lambda s: abs(s[0] - t0), default=(0.0, 0))[1]
        seconds = t1 - t0
        rows.append(dict(stage=name, seconds=seconds, points_per_s=n_points / seconds if seconds > 0 else None,
                         peak_mb=max(inside, default=nearest) / MB))
    stages = rows[1:-1]
    stage_sum = sum(r["seconds"] for r in stages)
    wall = run["wall_s"]
    started = next((t for t, text in run["lines"] if INPUTS_HEADER.search(text)), None)
    return dict(rows=rows, qgis_start_s=started, stage_names=[r["stage"] for r in stages], wall_s=wall,
                stages_s=stage_sum, gap_s=wall - stage_sum, gap_share=(wall - stage_sum) / wall,
                peak_mb=max((b for _, b in run["samples"]), default=0) / MB)


def run_pipeline(exe: str, checkout: Path, scene: dict, work: Path, label: str, extra: tuple = ()) -> dict:
    """One `qgis_process run roofrecon:reconstruct` of the tile with the plugin of `checkout`: its table."""
    home = _mkdir(work / f"qgis-home-{label}")
    env = qgis_env(checkout, home)
    enable_plugin(exe, env)
    out = work / f"outputs-{label}"
    shutil.rmtree(out, ignore_errors=True)
    out.mkdir(parents=True)
    command = [exe, "run", ALGORITHM, "--", f"POINTS={scene['points']}", f"MASK={scene['mask']}",
               f"OUTPUT_DTM={out / 'dtm.tif'}", f"OUTPUT_POINTS={out / 'points.laz'}",
               f"ROOFS={out / 'roofs.gpkg'}", f"BUILDINGS={out / 'buildings.gpkg'}",
               f"FOOTPRINTS={out / 'footprints.gpkg'}", f"CITYJSON={out / 'buildings.city.json'}", *extra]
    load_before = os.getloadavg()
    print(f"[{label}] {' '.join(command[:3])} ... ({scene['n_points']:,} points, "
          f"load {load_before[0]:.2f})", flush=True)
    run = run_logged(command, env)
    load_after = os.getloadavg()
    shutil.rmtree(out, ignore_errors=True)     # a 4 km2 tile's outputs are gigabytes
    if run["returncode"] != 0:
        tail = "\n".join(text for _, text in run["lines"][-15:])
        raise RuntimeError(f"{label}: qgis_process exited with {run['returncode']}:\n{tail}\n{run['stderr'][-2000:]}")
    table = stage_table(run, scene["n_points"])
    summary = next((found.group(0) for found in (MODELS_SUMMARY.search(text) for _, text in run["lines"]) if found), "")
    table.update(label=label, checkout=str(checkout), commit=_git(checkout, "rev-parse", "HEAD"),
                 n_points=scene["n_points"], size_m=scene["size_m"], models=summary,
                 cpu_s=run["cpu_s"], load_before=load_before, load_after=load_after, returncode=run["returncode"])
    print(f"[{label}] wall {table['wall_s']:.1f} s, peak {table['peak_mb']:.0f} MB, load "
          f"{load_after[0]:.2f} after", flush=True)
    return table


# -- the baseline ----------------------------------------------------------------------------------

def _git(cwd: Path, *args: str) -> str:
    return subprocess.run(["git", "-C", str(cwd), *args], capture_output=True, text=True, check=True).stdout.strip()


def _version(text: str) -> str:
    return next((line for line in text.splitlines() if line.startswith("version=")), "")


def default_baseline(repo: Path) -> tuple:
    """(commit, why): the newest commit whose metadata.txt version differs from the checkout's (the
    parent of the commit that set the current version), else the commit main (or HEAD) was at before
    today 00:00."""
    current = _version((repo / "metadata.txt").read_text())
    for sha in _git(repo, "log", "--format=%H", "--", "metadata.txt").split():
        parent = subprocess.run(["git", "-C", str(repo), "rev-parse", "-q", "--verify", f"{sha}^"],
                                capture_output=True, text=True).stdout.strip()
        shown = subprocess.run(["git", "-C", str(repo), "show", f"{parent}:metadata.txt"], capture_output=True,
                               text=True) if parent else None
        if shown is not None and shown.returncode == 0 and _version(shown.stdout) != current:
            return parent, f"the newest commit with metadata.txt's {_version(shown.stdout)}, not {current}"
    branch = "main" if subprocess.run(["git", "-C", str(repo), "rev-parse", "--verify", "-q", "main"],
                                      capture_output=True).returncode == 0 else "HEAD"
    midnight = datetime.datetime.combine(datetime.date.today(), datetime.time()).strftime("%Y-%m-%d %H:%M")
    sha = _git(repo, "log", "-1", "--first-parent", f"--before={midnight}", "--format=%H", branch)
    if not sha:
        raise SystemExit(f"no commit of {branch} before {midnight}: give --baseline")
    return sha, f"no release changed metadata.txt's {current}: the commit {branch} was at before {midnight}"


def baseline_checkout(repo: Path, ref: str, cache: Path) -> Path:
    """A git worktree of `ref` under the cache, with the checkout's venv and its own plugin link."""
    sha = _git(repo, "rev-parse", "--verify", f"{ref}^{{commit}}")
    tree = cache / f"baseline-{sha[:12]}"
    if not (tree / ".git").exists():
        shutil.rmtree(tree, ignore_errors=True)
        _git(repo, "worktree", "prune")
        _git(repo, "worktree", "add", "--detach", str(tree), sha)
    if not (tree / ".venv").exists():
        (tree / ".venv").symlink_to(REPO / ".venv", target_is_directory=True)
    link = _mkdir(tree / ".build" / "plugins") / "roofrecon"
    if not link.exists():
        link.symlink_to(tree, target_is_directory=True)
    return tree


# -- reports ---------------------------------------------------------------------------------------

def _fmt(value, digits=1):
    return "" if value is None else f"{value:,.{digits}f}"


def _load(table: dict) -> str:
    return "/".join(f"{x:.2f}" for x in table["load_before"]) + " before, " + \
        "/".join(f"{x:.2f}" for x in table["load_after"]) + " after (1/5/15-min load averages, 2 cores)"


def comparison_markdown(current: dict, baseline: dict = None, note: str = "") -> str:
    """The stage table of `current`, beside `baseline`'s (aligned by order) with the time ratio."""
    head = "| stage | s | points/s | peak MB |"
    rule = "|---|---:|---:|---:|"
    if baseline:
        head += " baseline s | baseline points/s | baseline peak MB | time ratio |"
        rule += "---:|---:|---:|---:|"
    lines = [f"## {current['size_m']:g} m tile, {current['n_points']:,} points: {current['models']}", "", head, rule]
    other = baseline["rows"] if baseline else [None] * len(current["rows"])
    if baseline and len(baseline["rows"]) != len(current["rows"]):
        other = other[:1] + [None] * (len(current["rows"]) - 2) + other[-1:]   # stages not alignable
    for row, old in zip(current["rows"], other):
        cells = [row["stage"], _fmt(row["seconds"]), _fmt(row["points_per_s"], 0), _fmt(row["peak_mb"], 0)]
        if baseline:
            cells += ["", "", "", ""] if old is None else \
                [_fmt(old["seconds"]), _fmt(old["points_per_s"], 0), _fmt(old["peak_mb"], 0),
                 _fmt(row["seconds"] / old["seconds"] if old["seconds"] > 0 else None, 2)]
        lines.append("| " + " | ".join(cells) + " |")
    for key, title in (("wall_s", "wall"), ("stages_s", "sum of stages"), ("cpu_s", "CPU time (all processes)")):
        now, then = current.get(key), baseline and baseline.get(key)
        cells = [f"**{title}**", _fmt(now), "", _fmt(current["peak_mb"], 0) if key == "wall_s" else ""]
        if baseline:
            cells += [_fmt(then), "", _fmt(baseline["peak_mb"], 0) if key == "wall_s" else "",
                      _fmt(now / then if now and then else None, 2)]
        lines.append("| " + " | ".join(cells) + " |")
    cells = ["**gap (wall - stages)**", f"{_fmt(current['gap_s'])} ({100 * current['gap_share']:.1f} %)", "", ""]
    if baseline:
        cells += [f"{_fmt(baseline['gap_s'])} ({100 * baseline['gap_share']:.1f} %)", "", "", ""]
    lines.append("| " + " | ".join(cells) + " |")
    lines += ["", "Read input runs from the process start to Step 1: "
              + ", ".join(f"{t['label']} {_fmt(t.get('qgis_start_s'))} s of it start QGIS and the plugin"
                          for t in (current, baseline) if t and t.get("qgis_start_s") is not None) + ".",
              f"Current: {current['commit'][:12]} ({current['checkout']}); load {_load(current)}."]
    if baseline:
        lines.append(f"Baseline: {baseline['commit'][:12]}, {note}; {baseline['models']}; load {_load(baseline)}. "
                     f"Its stages write and read a temporary LAZ each and its last stage writes the layers.")
    elif note:
        lines.append(note)
    return "\n".join(lines) + "\n"


def scaling_markdown(runs: list, fit: dict) -> str:
    lines = ["## Scaling: one scene kind, current code", "",
             "| tile | km2 | points | wall s | sum of stages s | CPU s | peak MB | 1-min load before / after |",
             "|---|---:|---:|---:|---:|---:|---:|---|"]
    for r in runs:
        lines.append(f"| {r['size_m']:g} m | {(r['size_m'] / 1000.0) ** 2:.2f} | {r['n_points']:,} | "
                     f"{_fmt(r['wall_s'])} | {_fmt(r['stages_s'])} | {_fmt(r.get('cpu_s'))} | "
                     f"{_fmt(r['peak_mb'], 0)} | "
                     f"{r['load_before'][0]:.2f} / {r['load_after'][0]:.2f} |")
    if fit:
        lines += ["", f"Exponents against points (least squares on log-log, {len(runs)} tiles): "
                      + ", ".join(f"{name} {fit[key]:.2f}" for key, name in (
                          ("wall", "wall"), ("stages", "sum of stages"), ("cpu", "CPU time"), ("memory", "peak memory"))
                          if key in fit) + "."]
    return "\n".join(lines) + "\n"


def scaling_exponents(runs: list) -> dict:
    import numpy as np

    if len(runs) < 2:
        return {}
    x = np.log([r["n_points"] for r in runs])
    return {key: float(np.polyfit(x, np.log([r[field] for r in runs]), 1)[0])
            for key, field in (("wall", "wall_s"), ("stages", "stages_s"), ("cpu", "cpu_s"), ("memory", "peak_mb"))
            if all(r.get(field) for r in runs)}


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--size", type=float, default=None, help=f"tile side, m (default {DEFAULT_SIZE_M:g})")
    parser.add_argument("--quick", action="store_true", help=f"a {QUICK_SIZE_M:g} m tile unless --size")
    parser.add_argument("--seed", type=int, default=0, help="scene seed")
    parser.add_argument("--baseline", default=None, help="git ref of the previous release (default: see above)")
    parser.add_argument("--no-baseline", action="store_true", help="the current code only")
    parser.add_argument("--scaling", action="store_true", help="tiles of --scaling-sizes, current code only")
    parser.add_argument("--scaling-sizes", type=float, nargs="+", default=list(SCALING_SIZES_M))
    parser.add_argument("--out", default=str(REPO / "bench_output"))
    parser.add_argument("--cache", default=str(REPO / ".cache" / "bench_pipeline"))
    parser.add_argument("--qgis-process", default=None, help="the qgis_process executable")
    parser.add_argument("--workers", type=int, default=None,
                        help="WORKERS of the current run (default: the algorithm's, one per core)")
    args = parser.parse_args(argv)
    out, cache = _mkdir(Path(args.out)), _mkdir(Path(args.cache))
    exe = args.qgis_process or find_qgis_process()
    extra = () if args.workers is None else (f"WORKERS={args.workers}",)
    stamp = datetime.datetime.now(datetime.timezone.utc).strftime("%Y-%m-%d %H:%M UTC")

    if args.scaling:
        runs = []
        for size in args.scaling_sizes:
            runs.append(run_pipeline(exe, REPO, scene_files(size, args.seed, cache), cache, f"current-{size:g}m",
                                     extra))
            fit = scaling_exponents(runs)
            text = f"# Pipeline scaling through qgis_process ({stamp})\n\n" + scaling_markdown(runs, fit)
            (out / "pipeline_scaling.md").write_text(text)     # after each tile: a stopped run keeps its rows
            (out / "pipeline_scaling.json").write_text(json.dumps(dict(runs=runs, exponents=fit), indent=1))
        print(text)
        return 0

    size = args.size if args.size is not None else QUICK_SIZE_M if args.quick else DEFAULT_SIZE_M
    scene = scene_files(size, args.seed, cache)
    current = run_pipeline(exe, REPO, scene, cache, "current", extra)
    baseline, note = None, ""
    if not args.no_baseline:
        sha, note = (_git(REPO, "rev-parse", args.baseline), f"--baseline {args.baseline}") if args.baseline \
            else default_baseline(REPO)
        try:
            baseline = run_pipeline(exe, baseline_checkout(REPO, sha, cache), scene, cache, "baseline")
        except RuntimeError as exc:
            note = f"the baseline {sha[:12]} ({note}) failed: {exc}"
            print(note, file=sys.stderr)
    text = f"# Pipeline through qgis_process ({stamp})\n\n" + comparison_markdown(current, baseline, note)
    (out / "pipeline_bench.md").write_text(text)
    (out / "pipeline_bench.json").write_text(json.dumps(dict(current=current, baseline=baseline, baseline_note=note,
                                                             scene=scene), indent=1))
    print(text)
    print(f"written: {out / 'pipeline_bench.md'}, {out / 'pipeline_bench.json'}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
