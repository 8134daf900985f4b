"""The workspace's layout rules, checked on the source tree (no ROS graph needed).

- every ``bihap_*`` package a module imports is declared in its ``package.xml``
  (``bihap_common`` is installed by ``bihap_msgs``);
- dependencies point one way: nothing but ``bihap_eval`` imports ``bihap_eval``;
- every executable lives in a module named like it (``X = pkg.sub.X:main``);
- test file basenames are unique (pytest.ini's import mode needs it).
"""
from __future__ import annotations

import ast
import re
import xml.etree.ElementTree as ET
from collections import Counter
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = sorted(p.parent.name for p in ROOT.glob("*/package.xml"))
#: Python packages installed by a workspace package other than the one of the same name.
PROVIDED_BY = {"bihap_common": "bihap_msgs"}
SKIP_PARTS = {"runs", "data", "__pycache__", "build", "install"}


def _sources(pkg: str) -> list[Path]:
    return [f for f in sorted((ROOT / pkg).rglob("*.py")) if not SKIP_PARTS & set(f.relative_to(ROOT).parts)]


def _imported_workspace_packages(path: Path) -> set[str]:
    tree = ast.parse(path.read_text(), filename=str(path))
    names: set[str] = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            names |= {a.name.split(".")[0] for a in node.names}
        elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
            names.add(node.module.split(".")[0])
    return {PROVIDED_BY.get(n, n) for n in names if n.startswith("bihap_")}


def _declared(pkg: str) -> set[str]:
    root = ET.parse(ROOT / pkg / "package.xml").getroot()
    tags = ("depend", "exec_depend", "build_depend", "test_depend", "build_export_depend")
    return {e.text.strip() for t in tags for e in root.iter(t) if e.text}


@pytest.mark.parametrize("pkg", [p for p in PACKAGES if p != "bihap_msgs"])
def test_package_xml_declares_every_workspace_package_its_code_imports(pkg: str):
    missing = {}
    for f in _sources(pkg):
        for dep in _imported_workspace_packages(f) - _declared(pkg) - {pkg}:
            missing.setdefault(dep, []).append(str(f.relative_to(ROOT)))
    assert not missing, f"{pkg}/package.xml does not declare: {missing}"


@pytest.mark.parametrize("pkg", ["bihap_policy", "bihap_device", "bihap_sim", "bihap_feedback", "bihap_msgs"])
def test_nothing_below_bihap_eval_imports_it(pkg: str):
    offenders = [str(f.relative_to(ROOT)) for f in _sources(pkg) if "bihap_eval" in _imported_workspace_packages(f)]
    assert not offenders, f"{pkg} imports bihap_eval in {offenders}"
    assert "bihap_eval" not in _declared(pkg)


def test_every_executable_lives_in_a_module_named_like_it():
    wrong = []
    for setup in sorted(ROOT.glob("*/setup.py")):
        for exe, target in re.findall(r"'(\w+) = ([\w.]+):main'", setup.read_text()):
            if target.rsplit(".", 1)[-1] != exe:
                wrong.append(f"{setup.parent.name}: {exe} -> {target}")
    assert not wrong, wrong


def test_test_file_basenames_are_unique():
    names = Counter(f.name for d in [*(ROOT / p / "test" for p in PACKAGES), ROOT / "tests"] if d.is_dir()
                    for f in d.glob("test_*.py"))
    assert not [n for n, c in names.items() if c > 1]
