"""The plugin loads and unloads in QGIS, registers its provider and algorithms, and runs headless."""
from __future__ import annotations

import json
import subprocess

from qgis.core import QgsApplication


def test_plugin_load_and_unload_registers_and_removes_everything(qgis_iface, qgis_processing):
    import roofrecon

    registry = QgsApplication.processingRegistry()
    if registry.providerById("roofrecon") is not None:  # the session fixture's copy
        registry.removeProvider(registry.providerById("roofrecon"))
    plugin = roofrecon.classFactory(qgis_iface)
    plugin.initGui()
    provider = registry.providerById("roofrecon")
    assert provider is not None
    ids = {a.id() for a in provider.algorithms()}
    assert "roofrecon:generatescene" in ids
    assert len(plugin.actions) >= 2
    plugin.unload()
    assert registry.providerById("roofrecon") is None
    assert plugin.actions == []


def test_plugin_processing_without_iface(qgis_processing):
    """qgis_process calls initProcessing() and never initGui(); that must be enough."""
    import roofrecon

    registry = QgsApplication.processingRegistry()
    if registry.providerById("roofrecon") is not None:
        registry.removeProvider(registry.providerById("roofrecon"))
    plugin = roofrecon.classFactory(None)
    plugin.initProcessing()
    assert registry.algorithmById("roofrecon:generatescene") is not None
    plugin.unload()
    assert registry.algorithmById("roofrecon:generatescene") is None


def test_every_algorithm_has_stable_names_and_help(roofrecon_provider):
    from qgis.core import QgsProcessingModelAlgorithm

    for alg in roofrecon_provider.algorithms():
        if isinstance(alg, QgsProcessingModelAlgorithm):
            continue
        assert alg.name().isidentifier() and alg.name() == alg.name().lower(), alg.name()
        assert alg.displayName() and alg.group() and alg.groupId()
        assert alg.shortHelpString(), f"{alg.id()} has no help"


def test_qgis_process_lists_the_provider(qgis_process):
    exe, env = qgis_process
    result = subprocess.run([exe, "list", "--json"], env=env, capture_output=True, text=True, timeout=300)
    assert result.returncode == 0, result.stderr
    listing = json.loads(result.stdout[result.stdout.index("{"):])
    assert "roofrecon" in listing["providers"]
    assert "roofrecon:generatescene" in listing["providers"]["roofrecon"]["algorithms"]
