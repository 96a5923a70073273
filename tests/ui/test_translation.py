"""Translations: the .ts compiles, the plugin installs the one matching the QGIS locale, every
algorithm's name and group is in it, and `make translations` keeps every string the plugin translates."""
from __future__ import annotations

import ast
import shutil
import subprocess
import sys
import xml.etree.ElementTree as ET
from pathlib import Path

import pytest
from qgis.core import QgsSettings
from qgis.PyQt.QtCore import QCoreApplication, QTranslator

REPO = Path(__file__).resolve().parents[2]
I18N = REPO / "i18n"


def _lrelease():
    exe = shutil.which("lrelease") or "/usr/lib/qt5/bin/lrelease"
    if not Path(exe).exists():
        pytest.skip("lrelease (qttools5-dev-tools) is not installed")
    return exe


def test_plugin_loads_the_translation_of_the_qgis_locale(qgis_app):
    subprocess.run([_lrelease(), "-silent", str(I18N / "roofrecon_fr.ts"), "-qm", str(I18N / "roofrecon_fr.qm")],
                   check=True)
    from roofrecon.plugin import load_translation

    settings = QgsSettings()
    old = settings.value("locale/userLocale", "")
    settings.setValue("locale/userLocale", "fr_FR")
    try:
        translator = load_translation()
        assert translator is not None
        assert QCoreApplication.translate("RoofRecon", "Reconstruct buildings…") == "Reconstruire les bâtiments…"
        QCoreApplication.removeTranslator(translator)
        settings.setValue("locale/userLocale", "xx_XX")
        assert load_translation() is None
    finally:
        settings.setValue("locale/userLocale", old)
    assert QCoreApplication.translate("RoofRecon", "Reconstruct buildings…") == "Reconstruct buildings…"


def test_every_algorithm_name_and_group_is_translated(roofrecon_provider):
    messages = {m.findtext("source"): m.find("translation")
                for m in ET.parse(I18N / "roofrecon_fr.ts").getroot().iter("message")}
    for alg in roofrecon_provider.algorithms():
        if alg.id().startswith("roofrecon:") and hasattr(alg, "DISPLAY_NAME"):
            for text in (alg.DISPLAY_NAME, alg.GROUP):
                assert text in messages, f"'{text}' missing from i18n/roofrecon_fr.ts: run scripts/update_translations.py"
                assert (messages[text].text or "").strip(), f"'{text}' has no French translation"


class _Recorder(QTranslator):
    """Translates nothing; records every RoofRecon string the plugin asks Qt to translate."""

    def __init__(self):
        super().__init__()
        self.asked = set()

    def translate(self, context, source, disambiguation=None, n=-1):
        if context == "RoofRecon":
            self.asked.add(source)
        return None

    def isEmpty(self):
        return False


def _messages(ts):
    return {m.findtext("source"): m.findtext("translation") for m in ET.parse(ts).getroot().iter("message")}


def _plugin_literals():
    """Every string literal of the plugin's Qt-facing code (the files the .ts is collected from)."""
    files = [*REPO.glob("*.py"), *REPO.glob("processing/**/*.py"), *REPO.glob("ui/**/*.py")]
    return {node.value for path in files for node in ast.walk(ast.parse(path.read_text(encoding="utf-8")))
            if isinstance(node, ast.Constant) and isinstance(node.value, str)}


def test_make_translations_keeps_every_string_and_translation(roofrecon_provider, tmp_path):
    """pylupdate5 -noobsolete sees neither DISPLAY_NAME/GROUP/HELP nor labels reaching tr() through a
    helper or a table (common.add_points_parameter, fit_primitives.NUMBERS): the target deleted them."""
    _lrelease()
    shutil.copy(I18N / "roofrecon_fr.ts", tmp_path)
    before = _messages(tmp_path / "roofrecon_fr.ts")
    run = subprocess.run(["make", "--no-print-directory", "translations", f"PY={sys.executable}",
                          f"I18N_DIR={tmp_path}"], cwd=REPO, capture_output=True, text=True)
    assert run.returncode == 0, run.stdout + run.stderr
    after = _messages(tmp_path / "roofrecon_fr.ts")
    in_source = _plugin_literals()
    assert sorted(s for s in before if s in in_source and s not in after) == []
    assert sorted(s for s, t in before.items() if t and s in after and after[s] != t) == []
    recorder = _Recorder()
    QCoreApplication.installTranslator(recorder)
    try:
        for alg in roofrecon_provider.algorithms():
            if hasattr(alg, "DISPLAY_NAME"):  # not the .model3 pipeline model
                created = alg.create()  # createInstance + initAlgorithm: every parameter's description
                created.displayName(), created.group(), created.shortHelpString()
    finally:
        QCoreApplication.removeTranslator(recorder)
    assert recorder.asked, "the recorder saw no translation"
    assert sorted(recorder.asked - set(after)) == []
    assert (tmp_path / "roofrecon_fr.qm").exists()
