"""The installable zip and the plugin metadata."""
from __future__ import annotations

import configparser
import subprocess
import zipfile
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]


def test_metadata_has_what_the_plugin_repository_requires():
    meta = configparser.ConfigParser()
    meta.read(REPO / "metadata.txt", encoding="utf-8")
    general = meta["general"]
    for key in ("name", "qgisMinimumVersion", "description", "about", "version", "author", "email",
                "repository", "tracker", "homepage", "category", "tags", "icon"):
        assert general.get(key), key
    assert general["name"] == "RoofRecon"
    assert general["hasProcessingProvider"] == "yes"
    assert general["qgisMinimumVersion"] == "3.22" and general["qgisMaximumVersion"] == "4.99"
    assert general["supportsQt6"] == "True"
    assert (REPO / general["icon"]).exists()


def test_zip_holds_the_plugin_without_tests_or_dev_files():
    out = subprocess.run(["bash", str(REPO / "scripts" / "make_zip.sh")], cwd=REPO, capture_output=True,
                         text=True, check=True).stdout.strip().splitlines()[-1]
    names = zipfile.ZipFile(REPO / out).namelist()
    assert all(n.startswith("roofrecon/") for n in names)
    for required in ("roofrecon/metadata.txt", "roofrecon/__init__.py", "roofrecon/plugin.py",
                     "roofrecon/LICENSE", "roofrecon/processing/provider.py", "roofrecon/core/io/point_cloud_io.py",
                     "roofrecon/i18n/roofrecon_fr.qm"):
        assert required in names, required
    for n in names:
        assert not n.startswith(("roofrecon/tests/", "roofrecon/scripts/", "roofrecon/.ci/",
                                 "roofrecon/benchmarks/", "roofrecon/.venv/", "roofrecon/.build/"))
        assert "__pycache__" not in n and not n.endswith(".pyc")
