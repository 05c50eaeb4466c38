"""The import graph of README's layout section, enforced.

    dart_interface          the contract: imports no other package of ours
      ^   ^   ^
      |   |   +---------+
    hsr_sim  dart_teleop  dart_trainer     side by side: never each other (the trainer may read
      ^        ^   ^         ^             bags through dart_teleop's public bag layer)
      +--------+---+---------+
                dart_bringup               launching: imports any of them

No module imports a private name (`_x`) of another package, no package imports one it does not
declare in its package.xml, and no file edits the module search path (code is reached through
the installed packages).
"""

import ast
import re
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
OURS = ("dart_interface", "hsr_sim", "dart_teleop", "dart_trainer", "dart_bringup",
        "dart_locomotion")  # fmt: skip
ALLOWED = {
    "dart_interface": set(),
    "hsr_sim": {"dart_interface"},
    "dart_teleop": {"dart_interface"},
    "dart_trainer": {"dart_interface", "dart_teleop"},
    "dart_bringup": set(OURS) - {"dart_bringup"},
    # The paper's locomotion experiment: the injector's noise models and the trainer's DART
    # estimates, the one implementation the ROS graph runs; no simulator, no launching.
    "dart_locomotion": {"dart_interface", "dart_teleop", "dart_trainer"},
}
# What dart_trainer may use of dart_teleop: the bag layer, nothing of its nodes.
BAG_LAYER = {"dart_teleop.bag", "dart_teleop.cdr", "dart_teleop.session", "dart_teleop.replay"}


def imports(path: Path):
    """(module, names) of every import statement in a file."""
    for node in ast.walk(ast.parse(path.read_text(), str(path))):
        if isinstance(node, ast.Import):
            for alias in node.names:
                yield alias.name, ()
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            yield node.module, tuple(a.name for a in node.names)


def modules_of(package: str) -> list[Path]:
    return sorted((ROOT / "src" / package / package).rglob("*.py"))


@pytest.mark.parametrize("package", OURS)
def test_a_package_imports_only_the_packages_below_it(package):
    crossing = []
    for path in modules_of(package):
        for module, _ in imports(path):
            top = module.split(".")[0]
            if top in OURS and top != package and top not in ALLOWED[package]:
                crossing.append(f"{path.relative_to(ROOT)} imports {module}")
            if package == "dart_trainer" and top == "dart_teleop" and module not in BAG_LAYER:
                crossing.append(f"{path.relative_to(ROOT)} imports {module} (not the bag layer)")
    assert not crossing, "\n".join(crossing)


@pytest.mark.parametrize("package", OURS)
def test_no_module_imports_a_private_name_of_another_package(package):
    private = []
    for path in modules_of(package):
        for module, names in imports(path):
            other = module.split(".")[0] in OURS and module.split(".")[0] != package
            private += [f"{path.relative_to(ROOT)}: {module}.{n}" for n in names
                        if other and n.startswith("_")]  # fmt: skip
            if other and any(part.startswith("_") for part in module.split(".")):
                private.append(f"{path.relative_to(ROOT)}: {module}")
    assert not private, "\n".join(private)


@pytest.mark.parametrize("package", OURS)
def test_every_package_imported_is_declared_in_package_xml(package):
    declared = set(re.findall(r"<exec_depend>(\w+)</exec_depend>",
                              (ROOT / "src" / package / "package.xml").read_text()))  # fmt: skip
    used = {m.split(".")[0] for p in modules_of(package) for m, _ in imports(p)}
    assert (used & set(OURS)) - {package} <= declared


def test_the_teleop_does_not_depend_on_the_simulator():
    """A real-robot user's keyboard session must not need MuJoCo: no import, no dependency."""
    xml = (ROOT / "src" / "dart_teleop" / "package.xml").read_text()
    assert "hsr_sim" not in xml and "mujoco" not in xml
    for path in modules_of("dart_teleop"):
        assert not [m for m, _ in imports(path) if m.split(".")[0] in ("hsr_sim", "mujoco")], path


def edits_search_path(path: Path) -> bool:
    """Whether a file calls insert/append/extend on the interpreter's module search path."""
    for node in ast.walk(ast.parse(path.read_text(), str(path))):
        if not (isinstance(node, ast.Call) and isinstance(node.func, ast.Attribute)):
            continue
        target = node.func.value
        if (node.func.attr in ("insert", "append", "extend") and isinstance(target, ast.Attribute)
                and target.attr == "path" and isinstance(target.value, ast.Name)
                and target.value.id == "sys"):  # fmt: skip
            return True
    return False


def test_no_file_edits_the_module_search_path():
    offenders = [
        str(p.relative_to(ROOT))
        for folder in ("src", "launch_scripts", "benchmarks", "tests")
        for p in (ROOT / folder).rglob("*.py")
        if edits_search_path(p)
    ]
    assert not offenders, offenders


def test_the_checker_sees_a_crossing(tmp_path):
    """The rule itself can fail: a module importing the simulator from the teleop is caught."""
    bad = tmp_path / "bad.py"
    bad.write_text("from hsr_sim.expert import Expert\nimport dart_teleop._hidden\n")
    found = list(imports(bad))
    assert ("hsr_sim.expert", ("Expert",)) in found and ("dart_teleop._hidden", ()) in found
    assert "hsr_sim" not in ALLOWED["dart_teleop"]
    edit = tmp_path / "edit.py"
    edit.write_text("import sys\nsys." + "path.insert(0, 'x')\n")
    assert edits_search_path(edit) and not edits_search_path(bad)
