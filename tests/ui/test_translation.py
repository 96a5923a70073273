"""Translations: the .ts compiles, the plugin installs the one matching the QGIS locale, and every
algorithm's name and group is in it."""
from __future__ import annotations

import shutil
import subprocess
import xml.etree.ElementTree as ET
from pathlib import Path

import pytest
from qgis.core import QgsSettings
from qgis.PyQt.QtCore import QCoreApplication

I18N = Path(__file__).resolve().parents[2] / "i18n"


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
