#!/usr/bin/env bash
# One-time (and safely repeatable) set-up on Debian 12: system packages, a venv that sees them,
# pinned pip packages, the plugin linked where QGIS looks, translations compiled, plugin enabled
# for qgis_process.
set -euo pipefail
cd "$(dirname "$0")/.."
REPO=$(pwd)
# pyenv's pythons first in PATH make qgis_process segfault and cannot import qgis
PATH=$(printf '%s' "$PATH" | tr ':' '\n' | grep -v '\.pyenv' | paste -sd: -)
export PATH

APT_PACKAGES="qgis python3-qgis qgis-providers python3-torch python3-open3d python3-rasterio
  python3-shapely python3-mapbox-earcut python3-scipy python3-matplotlib python3-venv python3-pip xvfb
  qttools5-dev-tools python3-dask python3-distributed python3-threadpoolctl make zip"
missing=""
for p in $APT_PACKAGES; do
  dpkg-query -W -f='${Status}' "$p" 2>/dev/null | grep -q "install ok installed" || missing="$missing $p"
done
if [ -n "$missing" ]; then
  echo "== installing Debian packages:$missing"
  SUDO=""; [ "$(id -u)" -eq 0 ] || SUDO="sudo"
  $SUDO apt-get update -qq
  DEBIAN_FRONTEND=noninteractive $SUDO apt-get install -y -qq --no-install-recommends $missing
fi

if [ ! -x .venv/bin/python ]; then
  echo "== creating .venv (with the system's QGIS, torch, open3d, rasterio)"
  /usr/bin/python3 -m venv --system-site-packages .venv
fi
stamp=.venv/.requirements-stamp
if [ ! -f "$stamp" ] || ! cmp -s <(cat requirements.txt requirements-dev.txt) "$stamp"; then
  echo "== installing pinned pip packages"
  .venv/bin/python -m pip install -q --disable-pip-version-check -r requirements-dev.txt
  cat requirements.txt requirements-dev.txt > "$stamp"
fi

mkdir -p .build/plugins
ln -sfn "$REPO" .build/plugins/roofrecon

if command -v lrelease >/dev/null 2>&1 || [ -x /usr/lib/qt5/bin/lrelease ]; then
  LRELEASE=$(command -v lrelease || echo /usr/lib/qt5/bin/lrelease)
  for ts in i18n/*.ts; do [ -e "$ts" ] && "$LRELEASE" -silent "$ts" -qm "${ts%.ts}.qm"; done
fi

QGIS_PROCESS=$(command -v qgis_process.bin || echo /usr/bin/qgis_process.bin)
enabled=$(QGIS_PLUGINPATH="$REPO/.build/plugins" QT_QPA_PLATFORM=offscreen \
  "$QGIS_PROCESS" plugins enable roofrecon 2>&1) \
  || echo "$enabled" | grep -q "already enabled" \
  || echo "warning: could not enable the plugin for qgis_process: $enabled"
echo "== set-up done: plugin at .build/plugins/roofrecon (QGIS_PLUGINPATH=$REPO/.build/plugins)"
