"""Every launch/<node>.launch.py is consistent with the node it launches (statically).

`launch` is not installable in the embedded environment, so these tests read the
launch files instead of running them; see tests/launch_check.py for what is checked.
"""
from __future__ import annotations

import os
import shutil
from pathlib import Path

import pytest
from launch_check import check_launch_file, declared_parameters, parse_launch_file

ROOT = Path(__file__).resolve().parent.parent
LAUNCH_FILES = sorted(ROOT.glob("*/launch/*.launch.py"))


def test_every_node_has_a_launch_file_and_a_config():
    from launch_check import console_scripts

    nodes = {(pkg.parent.name, exe) for pkg in ROOT.glob("*/setup.py")
             for exe in console_scripts(pkg) if exe != "train"}
    assert ("bihap_eval", "reference_generator") in nodes
    for pkg, exe in sorted(nodes):
        assert (ROOT / pkg / "launch" / f"{exe}.launch.py").is_file(), f"{pkg}/launch/{exe}.launch.py"
        assert (ROOT / pkg / "config" / f"{exe}.yaml").is_file(), f"{pkg}/config/{exe}.yaml"


@pytest.mark.parametrize("launch_file", LAUNCH_FILES, ids=lambda p: f"{p.parent.parent.name}/{p.name}")
def test_launch_file(launch_file: Path):
    problems = check_launch_file(launch_file, launch_file.parent.parent)
    missing = [p for p in problems if p.startswith("NOT IMPLEMENTED")]
    if missing and len(missing) == len(problems):
        pytest.skip("; ".join(missing))
    assert not problems, "\n".join(problems)


# ---------------------------------------------------------------- the checker itself
def _fake_package(tmp_path: Path, yaml_body: str, inline: str = "") -> Path:
    """A copy of bihap_eval's reference_generator launch setup with a different config."""
    pkg = tmp_path / "bihap_eval"
    (pkg / "launch").mkdir(parents=True)
    (pkg / "config").mkdir()
    (pkg / "bihap_eval" / "reference").mkdir(parents=True)
    shutil.copy(ROOT / "bihap_eval" / "setup.py", pkg / "setup.py")
    os.symlink(ROOT / "bihap_eval" / "bihap_eval" / "reference" / "reference_generator.py",
               pkg / "bihap_eval" / "reference" / "reference_generator.py")
    (pkg / "config" / "reference_generator.yaml").write_text(yaml_body)
    src = (ROOT / "bihap_eval" / "launch" / "reference_generator.launch.py").read_text()
    if inline:
        src = src.replace("{'use_sim_time': use_sim_time", "{'use_sim_time': use_sim_time, " + inline)
    (pkg / "launch" / "reference_generator.launch.py").write_text(src)
    return pkg


def test_checker_rejects_an_undeclared_parameter_name(tmp_path: Path):
    pkg = _fake_package(tmp_path, "reference_generator:\n  ros__parameters:\n    amplitud: 0.3\n")
    problems = check_launch_file(pkg / "launch" / "reference_generator.launch.py", pkg)
    assert any("does not declare parameter 'amplitud'" in p for p in problems), problems


def test_checker_rejects_a_wrong_type_and_a_wrong_inline_name(tmp_path: Path):
    pkg = _fake_package(tmp_path, "reference_generator:\n  ros__parameters:\n    rate: 25\n",
                        inline="'wavefrom': 'sine'")
    problems = check_launch_file(pkg / "launch" / "reference_generator.launch.py", pkg)
    assert any("'rate' is declared double" in p for p in problems), problems
    assert any("does not declare parameter 'wavefrom'" in p for p in problems), problems


def test_checker_rejects_a_wrong_section_name(tmp_path: Path):
    pkg = _fake_package(tmp_path, "reference_generatr:\n  ros__parameters:\n    rate: 25.0\n")
    problems = check_launch_file(pkg / "launch" / "reference_generator.launch.py", pkg)
    assert any("no 'reference_generator:'" in p for p in problems), problems


def test_checker_accepts_the_real_reference_generator_files():
    launch = ROOT / "bihap_eval" / "launch" / "reference_generator.launch.py"
    specs, problems = parse_launch_file(launch)
    assert not problems
    assert [(s.package, s.executable, s.name) for s in specs] == [
        ("bihap_eval", "reference_generator", "reference_generator")]
    assert check_launch_file(launch, launch.parent.parent) == []


def test_declared_parameters_of_the_reference_generator():
    mod = ROOT / "bihap_eval" / "bihap_eval" / "reference" / "reference_generator.py"
    declared = declared_parameters("bihap_eval.reference.reference_generator", mod)
    assert not declared.unresolved
    assert declared.params["rate"] == 25.0 and declared.params["waveform"] == "sine"
    assert "use_sim_time" in declared.params
