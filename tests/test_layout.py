"""The README's layout section lists the package's modules as they are, and the layers hold."""

import re
import subprocess
import sys
from pathlib import Path

from conftest import ROOT


def _listed() -> set[str]:
    text = (ROOT / "README.md").read_text()
    block = text.split("## Layout", 1)[1].split("```", 2)[1]
    return {m.group(1) for m in re.finditer(r"^\s{2}(\S+\.py)\s", block, re.M)}


def test_readme_layout_lists_every_module_and_no_missing_one():
    pkg = ROOT / "plir_twin"
    present = {str(p.relative_to(pkg)) for p in pkg.rglob("*.py") if p.name not in ("__init__.py", "__main__.py", "_lazy.py")}
    listed = _listed()
    assert listed, "no module found in the README's layout block"
    assert sorted(present - listed) == [], "modules missing from the README's layout"
    assert sorted(listed - present) == [], "README lists modules that do not exist"


def test_no_module_in_the_package_is_longer_than_600_lines():
    long = [f"{f.relative_to(ROOT)} ({n} lines)" for f in (ROOT / "plir_twin").rglob("*.py") if (n := len(f.read_text().splitlines())) > 600]
    assert long == []


def test_no_function_in_the_package_is_longer_than_60_lines():
    import ast

    long = []
    for f in (ROOT / "plir_twin").rglob("*.py"):
        for node in ast.walk(ast.parse(f.read_text())):
            if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)) and node.end_lineno - node.lineno + 1 > 60:
                long.append(f"{f.relative_to(ROOT)}:{node.lineno} {node.name} ({node.end_lineno - node.lineno + 1} lines)")
    assert long == []


def test_the_import_layers_hold():
    exe = Path(sys.executable).with_name("lint-imports")
    proc = subprocess.run([str(exe)], cwd=ROOT, capture_output=True, text=True)
    assert proc.returncode == 0, proc.stdout[-3000:]
    assert "1 kept, 0 broken" in proc.stdout
