#!/usr/bin/env bash
# The installable plugin zip, from committed files only (no tests, scripts, CI or dev files),
# with the translations compiled.
set -euo pipefail
cd "$(dirname "$0")/.."
version=$(sed -n 's/^version=//p' metadata.txt)
stage=$(mktemp -d)
trap 'rm -rf "$stage"' EXIT
mkdir -p "$stage/roofrecon" dist
git ls-files -z | grep -zv -E '^(tests/|scripts/|benchmarks/|\.ci/|\.gitignore|Makefile|pytest\.ini|requirements-dev\.txt)' \
  | xargs -0 -I{} cp --parents {} "$stage/roofrecon/"
LRELEASE=$(command -v lrelease || echo /usr/lib/qt5/bin/lrelease)
for ts in "$stage"/roofrecon/i18n/*.ts; do [ -e "$ts" ] && "$LRELEASE" -silent "$ts" -qm "${ts%.ts}.qm"; done
rm -f "dist/roofrecon-$version.zip"
(cd "$stage" && zip -qr "$OLDPWD/dist/roofrecon-$version.zip" roofrecon)
echo "dist/roofrecon-$version.zip"
