"""Count the bare threshold numbers of core/'s stage packages: numeric literals outside a named
constant (a module-level UPPER_CASE assignment, a dataclass field default, a keyword default of a
function) and other than plain arithmetic (0, 1, 2, 0.5, -1, 3, 90/180/360 degrees, indices and
array shapes) or a floating-point guard (|x| <= 1e-5: against a division by zero, not a threshold).

Usage: .venv/bin/python scripts/count_bare_numbers.py [--list] [package ...]
"""
from __future__ import annotations

import ast
import sys
from collections import Counter
from pathlib import Path

CORE = Path(__file__).resolve().parents[1] / "core"
PACKAGES = ("preparation", "roof_shape", "primitives", "models", "evaluation", "io", ".")  # ".": core's top
ARITHMETIC = {0, 1, 2, 0.5, -1, 3, 90, 180, 360}   # 3: xyz columns, a triangle's corners
GUARD = 1e-5
SHAPE_CALLS = {"reshape", "zeros", "ones", "empty", "full", "tile", "eye", "range", "repeat", "split_at",
               "unravel_index", "astype", "pack", "shapes"}   # array shapes, counts and format codes
BOOKKEEPING_CALLS = {"update", "part"}                      # progress shares


def _number(node):
    if isinstance(node, ast.Constant) and isinstance(node.value, (int, float)) and not isinstance(node.value, bool):
        return node.value
    if isinstance(node, ast.UnaryOp) and isinstance(node.op, ast.USub):
        v = _number(node.operand)
        return None if v is None else -v
    return None


def bare_numbers(path: Path):
    tree = ast.parse(path.read_text(), str(path))
    parents = {}
    for node in ast.walk(tree):
        for child in ast.iter_child_nodes(node):
            parents[child] = node
    named = set()
    for node in ast.walk(tree):
        if isinstance(node, (ast.Assign, ast.AnnAssign)) and parents.get(node) is tree:
            targets = node.targets if isinstance(node, ast.Assign) else [node.target]
            names = [n.id for t in targets for n in ast.walk(t) if isinstance(n, ast.Name)]
            if names and all(n.isupper() or n.startswith("_") and n[1:].isupper() for n in names):
                named.update(ast.walk(node.value) if node.value is not None else [])
        if isinstance(node, ast.AnnAssign) and isinstance(parents.get(node), ast.ClassDef) and node.value is not None:
            named.update(ast.walk(node.value))
        if isinstance(node, ast.arguments):
            for d in node.defaults + [d for d in node.kw_defaults if d is not None]:
                named.update(ast.walk(d))
    found = []
    for node in ast.walk(tree):
        value = _number(node)
        if value is None or node in named or value in ARITHMETIC or abs(value) <= GUARD:
            continue
        if isinstance(parents.get(node), ast.UnaryOp):
            continue  # counted as the negative number
        up, math = node, False
        while up in parents and not math:
            p = parents[up]
            if isinstance(p, ast.Subscript) and up is p.slice or isinstance(p, ast.Slice):
                math = True
            if isinstance(p, ast.keyword) and p.arg == "axis":
                math = True
            if isinstance(p, ast.Call) and up is not p.func:
                f = p.func
                name = f.attr if isinstance(f, ast.Attribute) else getattr(f, "id", "")
                math = name in BOOKKEEPING_CALLS or name in SHAPE_CALLS and isinstance(value, int)
            if isinstance(p, (ast.Call, ast.stmt)):
                break
            up = p
        if math:
            continue
        found.append((node.lineno, value))
    return found


def main(argv):
    listing = "--list" in argv
    packages = [a for a in argv if not a.startswith("--")] or PACKAGES
    total = Counter()
    for package in packages:
        for path in sorted((CORE / package).glob("*.py")):
            found = bare_numbers(path)
            total[package] += len(found)
            if listing and found:
                print(f"{path.relative_to(CORE.parent)}: " + ", ".join(f"{line}:{v}" for line, v in found))
    for package in packages:
        print(f"{'(top)' if package == '.' else package:12s} {total[package]:4d} bare threshold numbers")
    print(f"{'total':12s} {sum(total.values()):4d}")


if __name__ == "__main__":
    main(sys.argv[1:])
