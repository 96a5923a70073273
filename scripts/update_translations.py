"""Collect the plugin's user-visible strings into i18n/roofrecon_<lang>.ts, keeping existing translations.

All strings live in one Qt context, "RoofRecon", the context the plugin translates with at run time.
Strings are found by reading the source: literal arguments of tr(...), self.tr(...), alg.tr(...) and
QCoreApplication.translate("RoofRecon", ...), and the DISPLAY_NAME / GROUP / HELP class attributes of
algorithms. Usage: .venv/bin/python scripts/update_translations.py [lang ...]   (default: fr)
"""
from __future__ import annotations

import ast
import os
import subprocess
import sys
import xml.etree.ElementTree as ET

REPO = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
CONTEXT = "RoofRecon"
ATTRIBUTES = {"DISPLAY_NAME", "GROUP", "HELP"}


def source_files():
    out = subprocess.run(["git", "ls-files", "--cached", "--others", "--exclude-standard", "*.py"], cwd=REPO, capture_output=True, text=True).stdout.split()
    return [f for f in out if not f.startswith(("tests/", "scripts/", "benchmarks/", "core/"))]


def strings_in(path):
    tree = ast.parse(open(os.path.join(REPO, path), encoding="utf-8").read(), path)
    for node in ast.walk(tree):
        if isinstance(node, ast.Call):
            func = node.func
            name = func.attr if isinstance(func, ast.Attribute) else getattr(func, "id", "")
            args = node.args
            if name == "translate" and len(args) >= 2:
                args = args[1:]
            elif name != "tr":
                continue
            if args and isinstance(args[0], ast.Constant) and isinstance(args[0].value, str):
                yield args[0].value, node.lineno
        elif isinstance(node, ast.Assign) and len(node.targets) == 1:
            target = node.targets[0]
            if isinstance(target, ast.Name) and target.id in ATTRIBUTES and isinstance(node.value, ast.Constant) \
                    and isinstance(node.value.value, str) and node.value.value:
                yield node.value.value, node.lineno


def update(lang: str) -> str:
    ts_path = os.path.join(REPO, "i18n", f"roofrecon_{lang}.ts")
    known = {}
    if os.path.exists(ts_path):
        for message in ET.parse(ts_path).getroot().iter("message"):
            known[message.findtext("source")] = message.find("translation")
    root = ET.Element("TS", version="2.1", language=lang)
    context = ET.SubElement(root, "context")
    ET.SubElement(context, "name").text = CONTEXT
    seen = set()
    for path in sorted(source_files()):
        for text, line in strings_in(path):
            if text in seen:
                continue
            seen.add(text)
            message = ET.SubElement(context, "message")
            ET.SubElement(message, "location", filename=f"../{path}", line=str(line))
            ET.SubElement(message, "source").text = text
            old = known.get(text)
            translation = ET.SubElement(message, "translation")
            if old is not None and (old.text or "").strip():
                translation.text = old.text
            else:
                translation.set("type", "unfinished")
    ET.indent(root) if hasattr(ET, "indent") else None
    with open(ts_path, "w", encoding="utf-8") as f:
        f.write('<?xml version="1.0" encoding="utf-8"?>\n<!DOCTYPE TS>\n')
        f.write(ET.tostring(root, encoding="unicode"))
        f.write("\n")
    return ts_path


if __name__ == "__main__":
    for language in sys.argv[1:] or ["fr"]:
        print(update(language))
