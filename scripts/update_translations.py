"""Collect the plugin's user-visible strings into i18n/roofrecon_<lang>.ts, keeping existing translations.

All strings live in one Qt context, "RoofRecon", the context the plugin translates with at run time.
Strings are found by reading the source (pylupdate5 sees only the first kind):
- literal arguments of tr(...), self.tr(...), alg.tr(...) and QCoreApplication.translate("RoofRecon", ...);
- the DISPLAY_NAME / GROUP / HELP class attributes of algorithms;
- literals passed to a function that hands that argument to tr(), and that argument's default
  (common.add_points_parameter(self, "Labelled points"));
- the literals a loop variable takes when tr() is given the variable of a loop over a literal list or
  a module-level one (self.tr(label) for ..., label, ... in NUMBERS).
Usage: .venv/bin/python scripts/update_translations.py [--ts-dir DIR] [lang ...]   (default: i18n, fr)
"""
from __future__ import annotations

import argparse
import ast
import os
import subprocess
import xml.etree.ElementTree as ET

REPO = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
CONTEXT = "RoofRecon"
ATTRIBUTES = {"DISPLAY_NAME", "GROUP", "HELP"}
LOOPS = (ast.For, ast.ListComp, ast.SetComp, ast.GeneratorExp, ast.DictComp)


def source_files():
    out = subprocess.run(["git", "ls-files", "--cached", "--others", "--exclude-standard", "*.py"], cwd=REPO,
                         capture_output=True, text=True, check=True).stdout.split()
    return sorted(f for f in out if not f.startswith(("tests/", "scripts/", "benchmarks/", "core/")))


def _text(node):
    return node.value if isinstance(node, ast.Constant) and isinstance(node.value, str) and node.value else None


def _name(func):
    return func.attr if isinstance(func, ast.Attribute) else getattr(func, "id", "")


def _translated_argument(call):
    """The argument a tr(...) or translate("RoofRecon", ...) call translates, or None."""
    name, args = _name(call.func), call.args
    if name == "translate" and len(args) >= 2:
        return args[1]
    return args[0] if name == "tr" and args else None


def translating_functions(trees):
    """{function name: (position of the argument it translates, its name, its default node or None)}
    for functions that pass one of their own arguments to tr()."""
    found = {}
    for tree in trees.values():
        for fn in ast.walk(tree):
            if not isinstance(fn, ast.FunctionDef) or fn.name == "tr":
                continue
            params = fn.args.args
            defaults = dict(zip([p.arg for p in params[len(params) - len(fn.args.defaults):]], fn.args.defaults))
            for call in ast.walk(fn):
                arg = _translated_argument(call) if isinstance(call, ast.Call) else None
                if isinstance(arg, ast.Name) and arg.id in [p.arg for p in params]:
                    position = [p.arg for p in params].index(arg.id) - (params[0].arg == "self")
                    found[fn.name] = (position, arg.id, defaults.get(arg.id))
    return found


def _loop_values(target, iterable, lists):
    """{loop variable: its string literals} for `for target in iterable` over a literal list."""
    items = lists.get(iterable.id) if isinstance(iterable, ast.Name) else iterable
    if not isinstance(items, (ast.List, ast.Tuple)):
        return {}
    names = [target] if isinstance(target, ast.Name) else getattr(target, "elts", [])
    values = {}
    for item in items.elts:
        for name, part in zip(names, [item] if isinstance(target, ast.Name) else getattr(item, "elts", [])):
            if isinstance(name, ast.Name) and _text(part):
                values.setdefault(name.id, []).append(part.value)
    return values


def strings_in(tree, helpers):
    """(text, line) of every string the module's code translates."""
    lists = {t.id: node.value for node in tree.body if isinstance(node, ast.Assign)
             for t in node.targets if isinstance(t, ast.Name)}
    for node in ast.walk(tree):
        if isinstance(node, ast.Call):
            arg = _translated_argument(node)
            if _text(arg):
                yield arg.value, node.lineno
            if _name(node.func) in helpers:
                position, keyword, _ = helpers[_name(node.func)]
                args = node.args[position:position + 1] + [k.value for k in node.keywords if k.arg == keyword]
                yield from ((a.value, node.lineno) for a in args if _text(a))
        elif isinstance(node, ast.FunctionDef) and node.name in helpers and _text(helpers[node.name][2]):
            yield helpers[node.name][2].value, node.lineno
        elif isinstance(node, ast.Assign) and len(node.targets) == 1:
            target = node.targets[0]
            if isinstance(target, ast.Name) and target.id in ATTRIBUTES and _text(node.value):
                yield node.value.value, node.lineno
        if isinstance(node, LOOPS):
            loops = [(node.target, node.iter)] if isinstance(node, ast.For) else \
                [(g.target, g.iter) for g in node.generators]
            values = {}
            for target, iterable in loops:
                values.update(_loop_values(target, iterable, lists))
            for call in ast.walk(node):
                arg = _translated_argument(call) if isinstance(call, ast.Call) else None
                if isinstance(arg, ast.Name) and arg.id in values:
                    yield from ((text, call.lineno) for text in values[arg.id])


def update(lang: str, ts_dir: str = os.path.join(REPO, "i18n")) -> str:
    ts_path = os.path.join(ts_dir, f"roofrecon_{lang}.ts")
    known = {}
    if os.path.exists(ts_path):
        for message in ET.parse(ts_path).getroot().iter("message"):
            known[message.findtext("source")] = message.find("translation")
    trees = {path: ast.parse(open(os.path.join(REPO, path), encoding="utf-8").read(), path)
             for path in source_files()}
    helpers = translating_functions(trees)
    root = ET.Element("TS", version="2.1", language=lang)
    context = ET.SubElement(root, "context")
    ET.SubElement(context, "name").text = CONTEXT
    seen = set()
    for path, tree in trees.items():
        for text, line in sorted(strings_in(tree, helpers), key=lambda s: s[1]):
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
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--ts-dir", default=os.path.join(REPO, "i18n"), help="folder of the .ts files")
    parser.add_argument("lang", nargs="*", default=["fr"])
    options = parser.parse_args()
    for language in options.lang:
        print(update(language, options.ts_dir))
