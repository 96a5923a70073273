# RoofRecon: `make demo` sets everything up and reconstructs the built-in demo scene;
# `make test` runs the whole test suite. Both are safe to re-run.
SHELL := /bin/bash
PY := .venv/bin/python
export PROJ_DATA := /usr/share/proj
export QT_QPA_PLATFORM := offscreen
export QGIS_PLUGINPATH := $(CURDIR)/.build/plugins
# pyenv first in PATH breaks qgis_process and cannot import qgis
export PATH := $(shell printf '%s' "$$PATH" | tr ':' '\n' | grep -v '\.pyenv' | paste -sd: -)

.PHONY: setup demo test bench zip translations clean

setup:
	bash scripts/setup.sh

demo: setup
	$(PY) scripts/demo.py

test: setup
	$(PY) -m pytest

bench: setup
	$(PY) benchmarks/run_benchmarks.py
	$(PY) benchmarks/bench_robustness.py
	$(PY) benchmarks/bench_pipeline.py
	$(PY) benchmarks/bench_tiles.py

# Not pylupdate5 -noobsolete: it cannot see DISPLAY_NAME/GROUP/HELP or labels that reach tr() through
# a helper or a table, and deleted them from the .ts. I18N_DIR=... writes elsewhere (the tests do).
I18N_DIR ?= i18n
translations:
	$(PY) scripts/update_translations.py --ts-dir $(I18N_DIR) fr
	$$(command -v lrelease || echo /usr/lib/qt5/bin/lrelease) $(I18N_DIR)/roofrecon_fr.ts

zip: setup
	bash scripts/make_zip.sh

clean:
	rm -rf .build dist demo_output bench_output
