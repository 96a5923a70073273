#!/usr/bin/env bash
# Run the test suite on QGIS 3.40 LTR / Python 3.13 / numpy 2 / shapely 2 / torch 2: a Debian 13
# (trixie) root, built once with debootstrap and cached in .cache/ (git-ignored), with this checkout
# bind-mounted at its own path so tests, conftest's plugin link and ../shared/data work unchanged.
#
#   scripts/qgis340_root.sh [test] [PYTEST_ARGS...]   build if needed, run `python -m pytest` inside
#   scripts/qgis340_root.sh build                     build (or bring up to date) only
#   scripts/qgis340_root.sh run CMD [ARGS...]         any command inside (e.g. run qgis_process list)
#   scripts/qgis340_root.sh shell                     interactive shell inside
#   scripts/qgis340_root.sh clean                     delete the cached root
#
# Environment: QGIS340_ROOT (default .cache/qgis340-root), DEBIAN_MIRROR (default: the host's own
# Debian mirror from /etc/apt). Needs root (debootstrap, chroot, mount). Each run lives in private
# mount and PID namespaces (unshare; mounts also unmounted by a trap), so no mount or process
# outlives it, even when it fails or is killed. Prints the time of each build step and of the suite.
set -euo pipefail

REPO=$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd -P)
SHARED=$(dirname "$REPO")/shared
ROOT=${QGIS340_ROOT:-$REPO/.cache/qgis340-root}
SUITE=trixie
VENV=/opt/roofrecon-venv
# Debian packages first (numpy 2, shapely 2, torch 2 come from here); pip only for what Debian lacks.
# g++/python3-dev: cloth-simulation-filter has no cp313 wheel and builds from source. The tools
# scripts/setup.sh installs on the host (lrelease, zip, git for make_zip.sh, xvfb) are here too.
APT_PACKAGES="qgis python3-qgis qgis-providers python3-torch python3-open3d python3-rasterio
  python3-shapely python3-mapbox-earcut python3-scipy python3-laspy python3-matplotlib python3-pytest
  python3-dask python3-distributed python3-threadpoolctl python3-venv python3-pip g++ python3-dev
  ca-certificates qttools5-dev-tools zip git make xvfb"
BASE_MARKER=.roofrecon-base-complete
APT_MARKER=.roofrecon-apt-complete
PIP_MARKER=.roofrecon-pip-complete

log() { echo "[qgis340] $*" >&2; }
die() { log "error: $*"; exit 1; }
now() { date +%s; }

host_debian_mirror() {
  # First Debian archive URI the host's apt uses (deb822 .sources or one-line sources.list).
  local files=() f uri
  for f in /etc/apt/sources.list.d/*.sources /etc/apt/sources.list /etc/apt/sources.list.d/*.list; do
    [ -f "$f" ] && files+=("$f")
  done
  [ ${#files[@]} -gt 0 ] || { echo http://deb.debian.org/debian; return; }
  uri=$( { sed -n 's/^[[:space:]]*URIs:[[:space:]]*//p' "${files[@]}" | tr ' ' '\n'
           sed -n 's/^[[:space:]]*deb[[:space:]]\+\(\[[^]]*\][[:space:]]\+\)\?\([^[:space:]]\+\).*/\2/p' "${files[@]}"
         } 2>/dev/null | grep -E '/debian/?$' | head -n 1 || true)
  echo "${uri:-http://deb.debian.org/debian}"
}
MIRROR=${DEBIAN_MIRROR:-$(host_debian_mirror)}
MIRROR=${MIRROR%/}

recipe_hash() { printf '%s\n' "$@" | sha256sum | cut -c1-16; }
BASE_HASH=$(recipe_hash "$SUITE" "$MIRROR")
APT_HASH=$(recipe_hash "$BASE_HASH" $APT_PACKAGES)
pip_hash() { recipe_hash "$APT_HASH" "$VENV" "$(cat "$REPO/requirements.txt" "$REPO/requirements-dev.txt")"; }

mounts_under() { awk -v r="$1" '$5 == r || index($5, r "/") == 1 { print $5 }' /proc/self/mountinfo; }

# Run "$@" chrooted in the root, inside a private mount namespace with /proc, /sys, /dev/shm and,
# with BIND_CHECKOUT=1, the checkout (read-write) and ../shared (read-only) at their host paths.
in_root() {
  # A PID namespace too: when the run ends or is killed, nothing started inside outlives it.
  local pid rc=0
  unshare --mount --propagation private --pid --fork --kill-child -- bash -euo pipefail -c '
    R=$1 REPO=$2 SHARED=$3 BIND=$4; shift 4
    mounted=()
    cleanup() {
      local i
      for (( i=${#mounted[@]}-1; i>=0; i-- )); do umount -l "${mounted[i]}" 2>/dev/null || true; done
    }
    trap cleanup EXIT
    mnt() { mount "$@"; mounted+=("${!#}"); }
    mnt -t proc proc "$R/proc"
    mnt -t sysfs -o ro sysfs "$R/sys"
    mkdir -p "$R/dev/shm"; mnt -t tmpfs -o mode=1777 tmpfs "$R/dev/shm"
    if [ "$BIND" = 1 ]; then
      mkdir -p "$R$REPO"; mnt --bind "$REPO" "$R$REPO"
      if [ -d "$SHARED" ]; then
        mkdir -p "$R$SHARED"; mnt --bind "$SHARED" "$R$SHARED"
        mount -o remount,bind,ro "$R$SHARED"
      fi
    fi
    chroot "$R" "$@"
  ' in_root "$ROOT" "$REPO" "$SHARED" "${BIND_CHECKOUT:-0}" "$@" <&0 &
  pid=$!
  # unshare ignores SIGTERM while it waits; its death SIGKILLs the namespace (--kill-child)
  trap 'kill -KILL "$pid" 2>/dev/null || true' INT TERM HUP
  while :; do
    wait "$pid" && rc=0 || rc=$?
    kill -0 "$pid" 2>/dev/null || break
  done
  trap - INT TERM HUP
  return "$rc"
}

root_env() {
  # A clean environment (sets ENV_CMD): nothing of the host's PATH, PYTHONPATH or pyenv leaks in.
  local home=$1 tmp=$1/tmp
  [ -d "$ROOT$tmp" ] || tmp=/tmp
  ENV_CMD=(env -i PATH="$VENV/bin:/usr/local/sbin:/usr/local/bin:/usr/sbin:/usr/bin:/sbin:/bin"
    HOME="$home" XDG_RUNTIME_DIR="$home/runtime" TMPDIR="$tmp" LANG=C.UTF-8 LC_ALL=C.UTF-8
    QT_QPA_PLATFORM=offscreen PROJ_DATA=/usr/share/proj PYTHONDONTWRITEBYTECODE=1
    DEBIAN_FRONTEND=noninteractive QGIS_PLUGINPATH="$REPO/.build/plugins" CI="${CI:-}")
}

build_base() {
  local t0
  if [ -e "$ROOT" ]; then
    [ -z "$(mounts_under "$ROOT")" ] || die "something is mounted under $ROOT; not deleting it"
    log "removing incomplete or outdated root $ROOT"
    rm -rf --one-file-system "$ROOT"
  fi
  if ! command -v debootstrap >/dev/null 2>&1; then
    log "installing debootstrap on the host"
    apt-get update -qq
    DEBIAN_FRONTEND=noninteractive apt-get install -y -qq --no-install-recommends debootstrap >/dev/null
  fi
  mkdir -p "$(dirname "$ROOT")"
  t0=$(now)
  log "debootstrap --variant=minbase $SUITE from $MIRROR"
  debootstrap --variant=minbase "$SUITE" "$ROOT" "$MIRROR" > "$ROOT.debootstrap.log" 2>&1 \
    || { tail -n 20 "$ROOT.debootstrap.log" >&2; die "debootstrap failed (log: $ROOT.debootstrap.log)"; }
  log "debootstrap took $(( $(now) - t0 )) s"
  # A throw-away test root: no fsync per file, no docs, man pages or message catalogues.
  printf '%s\n' force-unsafe-io 'path-exclude=/usr/share/doc/*' 'path-exclude=/usr/share/man/*' \
    'path-exclude=/usr/share/info/*' 'path-exclude=/usr/share/locale/*' > "$ROOT/etc/dpkg/dpkg.cfg.d/roofrecon"
  printf '%s\n' 'Acquire::Languages "none";' 'APT::Install-Recommends "false";' > "$ROOT/etc/apt/apt.conf.d/90roofrecon"
  echo "$BASE_HASH" > "$ROOT/$BASE_MARKER"
}

build_apt() {
  # Also brings an existing root up to date when APT_PACKAGES grows (apt-get install is idempotent).
  local t0; t0=$(now)
  rm -f "$ROOT/$APT_MARKER"
  cp -L /etc/resolv.conf "$ROOT/etc/resolv.conf"
  log "apt-get install (QGIS 3.40, torch, open3d, ...)"
  root_env /root; in_root "${ENV_CMD[@]}" bash -c "apt-get update -qq && apt-get install -y -qq --no-install-recommends $(echo $APT_PACKAGES) && apt-get clean" \
    > "$ROOT.apt.log" 2>&1 || { tail -n 20 "$ROOT.apt.log" >&2; die "apt-get in the root failed (log: $ROOT.apt.log)"; }
  log "apt-get took $(( $(now) - t0 )) s"
  echo "$APT_HASH" > "$ROOT/$APT_MARKER"
}

build_pip() {
  local t0 cert
  t0=$(now)
  rm -f "$ROOT/$PIP_MARKER"
  # pip in the root trusts what the host's pip trusts (a TLS-inspecting proxy's CA, if any).
  cert=${PIP_CERT:-${REQUESTS_CA_BUNDLE:-/etc/ssl/certs/ca-certificates.crt}}
  [ -f "$cert" ] && cp -L "$cert" "$ROOT/etc/ssl/certs/roofrecon-host-ca.crt"
  mkdir -p "$ROOT/tmp/roofrecon-req"
  cp "$REPO/requirements.txt" "$REPO/requirements-dev.txt" "$ROOT/tmp/roofrecon-req/"
  log "venv $VENV (--system-site-packages) and pip packages Debian lacks"
  # requirements.txt minus what Debian provides (pip sees it as satisfied), plus pytest-qgis from
  # requirements-dev.txt; pytest stays Debian's. The constraint keeps Debian's numpy 2.
  root_env /root; in_root "${ENV_CMD[@]}" bash -euo pipefail -c '
    VENV=$1; cd /tmp/roofrecon-req
    [ -f /etc/ssl/certs/roofrecon-host-ca.crt ] && export PIP_CERT=/etc/ssl/certs/roofrecon-host-ca.crt
    export PIP_DISABLE_PIP_VERSION_CHECK=1 PIP_DEFAULT_TIMEOUT=120
    rm -rf "$VENV"; python3 -m venv --system-site-packages "$VENV"
    python3 -c "import numpy; print(\"numpy==\" + numpy.__version__)" > constraints.txt
    grep -iE "^pytest-qgis[=<>~ ]" requirements-dev.txt > dev-only.txt
    "$VENV/bin/pip" install -q -c constraints.txt -r requirements.txt -r dev-only.txt
    "$VENV/bin/python" -c "import numpy, sys; sys.exit(0 if numpy.__file__.startswith(\"/usr/lib/python3/\") else \"pip replaced Debian numpy: \" + numpy.__file__)"
  ' pip "$VENV" > "$ROOT.pip.log" 2>&1 || { tail -n 30 "$ROOT.pip.log" >&2; die "pip in the root failed (log: $ROOT.pip.log)"; }
  rm -rf "$ROOT/tmp/roofrecon-req"
  pip_hash > "$ROOT/$PIP_MARKER"
  log "pip took $(( $(now) - t0 )) s"
}

ensure_root() {
  [ "$(id -u)" -eq 0 ] || die "needs root (debootstrap, chroot, mount): run it with sudo"
  mkdir -p "$(dirname "$ROOT")"
  # Runs hold a shared lock, a build an exclusive one: no build deletes a root that is in use.
  exec 9>"$ROOT.lock"
  flock -s 9
  root_complete && return 0
  flock -u 9; flock -x 9
  local t0; t0=$(now)
  if [ "$(cat "$ROOT/$BASE_MARKER" 2>/dev/null)" != "$BASE_HASH" ]; then
    build_base
  fi
  if [ "$(cat "$ROOT/$APT_MARKER" 2>/dev/null)" != "$APT_HASH" ]; then
    rm -f "$ROOT/$PIP_MARKER"
    build_apt
  fi
  if [ "$(cat "$ROOT/$PIP_MARKER" 2>/dev/null)" != "$(pip_hash)" ]; then
    build_pip
  fi
  log "root ready in $(( $(now) - t0 )) s: $ROOT"
  flock -s 9
}

root_complete() {
  [ "$(cat "$ROOT/$BASE_MARKER" 2>/dev/null)" = "$BASE_HASH" ] &&
    [ "$(cat "$ROOT/$APT_MARKER" 2>/dev/null)" = "$APT_HASH" ] &&
    [ "$(cat "$ROOT/$PIP_MARKER" 2>/dev/null)" = "$(pip_hash)" ]
}

run_inside() {
  # $1: working directory inside; rest: command. HOME is a fresh temp dir, removed afterwards.
  local wd=$1; shift
  local home rc=0
  home=$(mktemp -d "$ROOT/tmp/home.XXXXXX")
  mkdir -m 700 "$home/runtime" "$home/tmp"
  root_env "${home#"$ROOT"}"
  BIND_CHECKOUT=1 in_root "${ENV_CMD[@]}" bash -c 'cd "$1"; shift; exec "$@"' run "$wd" "$@" || rc=$?
  rm -rf --one-file-system "$home"
  return "$rc"
}

versions() {
  # Versions from package metadata: importing torch only to print its version costs seconds.
  run_inside / python -c '
import sys
from importlib.metadata import PackageNotFoundError, version
from qgis.core import Qgis
def v(name):
    try:
        return version(name)
    except PackageNotFoundError:
        return "?"
print(f"[qgis340] QGIS {Qgis.version()}, Python {sys.version.split()[0]}, "
      + ", ".join(f"{p} {v(p)}" for p in ("numpy", "shapely", "torch", "scipy", "laspy", "rasterio")))' >&2
}

cmd=${1:-test}
[ $# -gt 0 ] && shift
case "$cmd" in
  build) ensure_root; versions ;;
  test)
    ensure_root; versions
    t0=$(now); rc=0
    run_inside "$REPO" python -m pytest "$@" || rc=$?
    log "test suite took $(( $(now) - t0 )) s (exit $rc)"
    exit "$rc" ;;
  run | shell)
    # As after `make setup`: the plugin linked where QGIS_PLUGINPATH points and enabled for qgis_process
    # (in this run's fresh profile; the test suite's conftest does that itself).
    [ "$cmd" = shell ] && set -- bash -i
    [ $# -gt 0 ] || die "run needs a command"
    ensure_root
    mkdir -p "$REPO/.build/plugins"; ln -sfn "$REPO" "$REPO/.build/plugins/roofrecon"
    run_inside "$REPO" bash -c 'qgis_process.bin plugins enable roofrecon >/dev/null 2>&1 || true; exec "$@"' \
      enable "$@" ;;
  clean)
    exec 9>"$ROOT.lock"; flock -x 9
    [ -z "$(mounts_under "$ROOT")" ] || die "something is mounted under $ROOT"
    rm -rf --one-file-system "$ROOT" "$ROOT".*.log; log "removed $ROOT" ;;
  *) sed -n '2,16p' "$0"; exit 2 ;;
esac
