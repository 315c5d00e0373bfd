"""The house rules of CONTRIBUTING.md, checked on the source: floors, headless imports, public names only
across a module's border, module and function size, environment pins. Each rule is a function of a
source tree, and the self-tests at the end plant every forbidden arrow in a temporary copy of the
library and see it caught."""
from __future__ import annotations

import ast
import json
import re
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
PKG = ROOT / "course_lib"

# The floors of CONTRIBUTING.md. 1 maths; 2 models; 2.5 estimators (they import models, never the other way);
# 3 data and studies. Modules whose name starts with "_" are the package's private helpers (0).
FLOOR = {
    "lsq": 1, "optim": 1, "robust": 1, "rotations": 1,
    "geodesy": 2, "gnss": 2, "gnss_broadcast": 2, "gnss_corrections": 2, "process": 2, "imu": 2,
    "imu_calibration": 2, "ins": 2, "ins_error_model": 2, "camera": 2,
    "kalman": 2.5, "gnss_ins": 2.5, "fgo": 2.5, "rtk": 2.5, "preintegration": 2.5,
    "gnss_ins_graph": 2.5,
    "scenarios": 3, "scenarios_rtk": 3, "constellation": 3, "datasets": 3, "rtk_data": 3, "studies": 3,
}
SIDE = {"plots", "widgets", "checks", "checks_assignment2", "checks_camera", "yourturn"}
GUI = ("matplotlib", "ipywidgets", "IPython")
GUI_ALLOWED = {"plots", "widgets"}
MAX_MODULE_LINES = 600
MAX_FUNCTION_LINES = 80


# --- reading a source tree ---------------------------------------------------------------------------

def unit_of(pkg: Path, path: Path) -> str:
    """The top-level module or sub-package a file belongs to: fgo/graph.py -> 'fgo'."""
    rel = path.relative_to(pkg)
    return rel.parts[0] if len(rel.parts) > 1 else rel.stem


def dotted(pkg: Path, path: Path) -> str:
    rel = path.relative_to(pkg).with_suffix("")
    parts = [p for p in rel.parts if p != "__init__"]
    return ".".join(["course_lib", *parts])


def library_files(pkg: Path) -> list[Path]:
    return sorted(p for p in pkg.rglob("*.py") if "__pycache__" not in p.parts and p != pkg / "__init__.py")


def _resolve_relative(module_dotted: str, is_package: bool, level: int, name: str | None) -> str:
    base = module_dotted.split(".")
    if not is_package:
        base = base[:-1]
    base = base[: len(base) - (level - 1)] if level > 1 else base
    return ".".join(base + ([name] if name else []))


def _module_level(tree: ast.Module):
    """The statements run when the module is imported (not those inside functions or classes)."""
    stack = list(tree.body)
    while stack:
        node = stack.pop()
        yield node
        if isinstance(node, (ast.If, ast.Try, ast.With)):
            for field in ("body", "orelse", "finalbody", "handlers"):
                stack.extend(getattr(node, field, []) or [])
        elif isinstance(node, ast.ExceptHandler):
            stack.extend(node.body)


def imports_of(pkg: Path, path: Path, *, module_level_only: bool = False):
    """(imported dotted name, imported attribute names, line) for every import in a library file
    (only those run at import time with module_level_only)."""
    tree = ast.parse(path.read_text(encoding="utf-8"))
    me = dotted(pkg, path)
    is_pkg = path.name == "__init__.py"
    for node in (_module_level(tree) if module_level_only else ast.walk(tree)):
        if isinstance(node, ast.Import):
            for a in node.names:
                yield a.name, (), node.lineno
        elif isinstance(node, ast.ImportFrom):
            names = tuple(a.name for a in node.names)
            if node.level:
                mod = _resolve_relative(me, is_pkg, node.level, node.module)
                if node.module is None:
                    for n in names:  # from . import gnss
                        yield f"{mod}.{n}", (), node.lineno
                    continue
                yield mod, names, node.lineno
            elif node.module:
                yield node.module, names, node.lineno


def floor_problems(pkg: Path) -> list[str]:
    """Imports that go up a floor, into the side wing, or to a GUI toolkit; unclassified modules."""
    found = []
    for path in library_files(pkg):
        me = unit_of(pkg, path)
        if me.startswith("_"):
            continue
        if me not in FLOOR and me not in SIDE:
            found.append(f"{path.relative_to(pkg)}: module '{me}' is on no floor of CONTRIBUTING.md")
            continue
        for name, _, line in imports_of(pkg, path):
            where = f"{path.relative_to(pkg)}:{line}"
            if name.startswith("course_lib."):
                other = name.split(".")[1]
                if other == me or other.startswith("_") or me in SIDE:
                    continue
                if other in SIDE:
                    found.append(f"{where} imports course_lib.{other} (floors never import the side wing)")
                elif other not in FLOOR:
                    found.append(f"{where} imports course_lib.{other}, which is on no floor")
                elif FLOOR[other] > FLOOR[me]:
                    found.append(f"{where}: {me} (floor {FLOOR[me]}) imports {other} (floor {FLOOR[other]})")
            elif me not in GUI_ALLOWED and name.split(".")[0] in GUI:
                found.append(f"{where} imports {name}: only plots and widgets may")
    return found


def _import_module_targets(tree: ast.AST, me: str, is_pkg: bool) -> list[tuple[str, int]]:
    """Modules named by literal `importlib.import_module("course_lib.x")` / `import_module(".x", __package__)`
    calls (an f-string names no fixed module and is left out)."""
    found = []
    for node in ast.walk(tree):
        if not (isinstance(node, ast.Call) and node.args and isinstance(node.args[0], ast.Constant)
                and isinstance(node.args[0].value, str)):
            continue
        func = node.func
        name = func.attr if isinstance(func, ast.Attribute) else func.id if isinstance(func, ast.Name) else ""
        if name != "import_module":
            continue
        target = node.args[0].value
        if target.startswith("."):
            level = len(target) - len(target.lstrip("."))
            target = _resolve_relative(me, is_pkg, level, target.lstrip(".") or None)
        found.append((target, node.lineno))
    return found


def module_import_graph(pkg: Path) -> dict[str, set[str]]:
    """Every library file's imports of other library files, each file a node of its own (a package's
    __init__ is the node of the package), counting imports inside functions (lazy re-exports) and literal
    importlib.import_module calls: any of them closes a cycle once both sides have run."""
    files = {dotted(pkg, p): p for p in library_files(pkg)}
    graph: dict[str, set[str]] = {}
    for me, path in files.items():
        is_pkg = path.name == "__init__.py"
        tree = ast.parse(path.read_text(encoding="utf-8"))
        targets = [(name, names) for name, names, _ in imports_of(pkg, path)]
        targets += [(name, ()) for name, _ in _import_module_targets(tree, me, is_pkg)]
        for name, names in targets:
            if not name.startswith("course_lib."):
                continue
            hits = [f"{name}.{n}" for n in names if f"{name}.{n}" in files]  # from .pkg import module
            if len(hits) < len(names) or not names:
                mod = name
                while mod not in files and "." in mod:  # an attribute import: its module
                    mod = mod.rsplit(".", 1)[0]
                if mod in files:
                    hits.append(mod)
            graph.setdefault(me, set()).update(h for h in hits if h != me)
    return graph


def cycle_problems(pkg: Path) -> list[str]:
    """Import cycles between library files, lazy ones included (see module_import_graph)."""
    graph = module_import_graph(pkg)
    found, state = [], {}

    def short(m):
        return m.removeprefix("course_lib.")

    def visit(u, stack):
        state[u] = 1
        for v in sorted(graph.get(u, ())):
            if state.get(v) == 1 and v in stack:
                found.append(" -> ".join(short(m) for m in stack[stack.index(v):] + [v]))
            elif v not in state:
                visit(v, stack + [v])
        state[u] = 2

    for u in sorted(graph):
        if u not in state:
            visit(u, [u])
    return found


# --- private names -------------------------------------------------------------------------------------

def _course_lib_aliases(tree: ast.AST, module_dotted: str | None = None, is_package: bool = False) -> dict[str, str]:
    """Local names bound to course_lib modules in a source: {'fgo': 'course_lib.fgo', ...}."""
    aliases = {}
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            for a in node.names:
                if a.name.startswith("course_lib"):
                    aliases[a.asname or a.name.split(".")[0]] = a.name if a.asname else "course_lib"
        elif isinstance(node, ast.ImportFrom):
            mod = node.module or ""
            if node.level and module_dotted:
                mod = _resolve_relative(module_dotted, is_package, node.level, node.module)
            if mod.startswith("course_lib"):
                for a in node.names:
                    aliases[a.asname or a.name] = f"{mod}.{a.name}"
    return aliases


PROTOCOL = ("_ipython_display_", "_repr_", "_asdict", "_replace", "_fields", "_make", "_value2member_map_",
            "_member_map_", "_missing_")


def defined_private_names(*sources: str) -> set[str]:
    """Private names a source defines itself: functions, classes, and attributes it assigns."""
    names = set()
    for src in sources:
        for node in ast.walk(ast.parse(src)):
            if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef, ast.ClassDef)):
                names.add(node.name)
            elif isinstance(node, ast.Attribute) and isinstance(node.ctx, ast.Store):
                names.add(node.attr)
            elif isinstance(node, ast.Name) and isinstance(node.ctx, ast.Store):
                names.add(node.id)
            elif isinstance(node, ast.arg):
                names.add(node.arg)
    return {n for n in names if n.startswith("_")}


def private_uses(source: str, *, owner_unit: str | None = None, module_dotted: str | None = None,
                 is_package: bool = False, own_names: set[str] | None = None) -> list[tuple[int, str]]:
    """(line, 'module._name') for every private course_lib name a source uses from another unit,
    and (line, 'obj._name') for a private attribute of an object that this unit does not define
    (a private method of another module's class called from outside)."""
    tree = ast.parse(source)
    own = defined_private_names(source) if own_names is None else own_names
    found = []
    for node in ast.walk(tree):
        if isinstance(node, ast.ImportFrom):
            mod = node.module or ""
            if node.level and module_dotted:
                mod = _resolve_relative(module_dotted, is_package, node.level, node.module)
            if not mod.startswith("course_lib"):
                continue
            parts = mod.split(".")
            unit = parts[1] if len(parts) > 1 else None
            for a in node.names:
                target_unit = unit or a.name
                if target_unit == owner_unit or target_unit.startswith("_"):
                    continue
                if a.name.startswith("_") and not a.name.startswith("__"):
                    found.append((node.lineno, f"{mod}.{a.name}"))
    aliases = _course_lib_aliases(tree, module_dotted, is_package)
    for node in ast.walk(tree):
        if isinstance(node, ast.Attribute) and node.attr.startswith("_") and not node.attr.startswith("__"):
            chain, base = [node.attr], node.value
            while isinstance(base, ast.Attribute):
                chain.append(base.attr)
                base = base.value
            if isinstance(base, ast.Name) and base.id in aliases:
                full = aliases[base.id].split(".") + chain[::-1]
                unit = full[1] if len(full) > 1 else None
                if unit and (unit == owner_unit or unit.startswith("_")):
                    continue
                if unit is None and owner_unit is not None:
                    continue
                found.append((node.lineno, ".".join(full)))
            elif len(chain) == 1 and not node.attr.startswith(PROTOCOL) and node.attr not in own:
                if isinstance(base, ast.Name) and base.id in ("self", "cls"):
                    continue
                if isinstance(base, ast.Call) and isinstance(base.func, ast.Name) and base.func.id == "super":
                    continue
                found.append((node.lineno, f"<object>.{node.attr}"))
    return found


def notebook_code(path: Path) -> str:
    """A notebook's code cells as one Python source (IPython magics and shell lines blanked)."""
    nb = json.loads(path.read_text(encoding="utf-8"))
    lines = []
    for cell in nb["cells"]:
        if cell["cell_type"] != "code":
            continue
        src = "".join(cell["source"]) if isinstance(cell["source"], list) else cell["source"]
        for ln in src.splitlines():
            lines.append("" if ln.lstrip().startswith(("%", "!")) else ln)
        lines.append("")
    return "\n".join(lines)


def private_name_problems(root: Path) -> list[str]:
    """Private names used across a module's border: in the library, notebooks, benchmarks, tools,
    solutions, and in tests other than the module's own test file (tests of internals may stay)."""
    pkg = root / "course_lib"
    found = []
    unit_sources: dict[str, list[str]] = {}
    for path in library_files(pkg):
        unit_sources.setdefault(unit_of(pkg, path), []).append(path.read_text(encoding="utf-8"))
    unit_names = {u: defined_private_names(*srcs) for u, srcs in unit_sources.items()}
    for path in library_files(pkg):
        unit = unit_of(pkg, path)
        for line, name in private_uses(path.read_text(encoding="utf-8"), owner_unit=unit,
                                       module_dotted=dotted(pkg, path), is_package=path.name == "__init__.py",
                                       own_names=unit_names[unit]):
            found.append(f"{path.relative_to(root)}:{line} uses {name}")
    for folder in ("notebooks", "solutions"):
        for path in sorted((root / folder).rglob("*.ipynb")):
            if ".ipynb_checkpoints" in path.parts:
                continue
            for line, name in private_uses(notebook_code(path)):
                found.append(f"{path.relative_to(root)} (code line {line}) uses {name}")
    for folder in ("benchmarks", "tools", "tests"):
        for path in sorted((root / folder).rglob("*.py")):
            own = None
            if folder == "tests" and path.stem.startswith("test_"):
                own = path.stem[5:]
                if own not in FLOOR and own not in SIDE:  # test_nist.py and the like: no owner module
                    own = None
            text = path.read_text(encoding="utf-8")
            names = defined_private_names(text) | unit_names.get(own, set())
            for line, name in private_uses(text, owner_unit=own, own_names=names):
                found.append(f"{path.relative_to(root)}:{line} uses {name}")
    return found


# --- size ----------------------------------------------------------------------------------------------

def size_problems(pkg: Path) -> list[str]:
    """Modules over MAX_MODULE_LINES and functions over MAX_FUNCTION_LINES lines, unless their
    docstring says why (a line starting with 'Long because')."""
    found = []
    for path in library_files(pkg):
        text = path.read_text(encoding="utf-8")
        tree = ast.parse(text)
        n = len(text.splitlines())
        doc = ast.get_docstring(tree) or ""
        if n > MAX_MODULE_LINES and "Long because" not in doc:
            found.append(f"{path.relative_to(pkg)} has {n} lines (more than {MAX_MODULE_LINES})")
        for node in ast.walk(tree):
            if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)):
                length = node.end_lineno - node.lineno + 1
                if length > MAX_FUNCTION_LINES and "Long because" not in (ast.get_docstring(node) or ""):
                    found.append(f"{path.relative_to(pkg)}:{node.lineno} {node.name}() has {length} lines")
    return found


# --- the rules on the real tree --------------------------------------------------------------------

def test_imports_only_go_down_and_every_module_has_a_floor():
    assert floor_problems(PKG) == []


def test_no_import_cycles_between_modules():
    assert cycle_problems(PKG) == []


def test_only_public_names_cross_a_module_border():
    assert private_name_problems(ROOT) == []


def test_modules_and_functions_are_small_enough_to_hold_in_mind():
    assert size_problems(PKG) == []


def test_estimators_import_headless():
    """`import course_lib.fgo` (and every floor module) pulls in no matplotlib or ipywidgets."""
    mods = sorted({dotted(PKG, p) for p in library_files(PKG) if unit_of(PKG, p) in FLOOR})
    code = ("import sys, importlib\n"
            f"for m in {mods!r}: importlib.import_module(m)\n"
            "bad = [g for g in ('matplotlib', 'ipywidgets') if g in sys.modules]\n"
            "print(','.join(bad))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=ROOT)
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip() == "", f"floor modules imported {out.stdout.strip()}"


def test_every_public_module_loads_through_the_package():
    import importlib

    import course_lib

    for name in course_lib._submodules():
        assert getattr(course_lib, name) is importlib.import_module(f"course_lib.{name}")
    with pytest.raises(AttributeError):
        course_lib.no_such_module  # noqa: B018


def _pinned_lines(path: Path) -> list[str]:
    return [ln.strip() for ln in path.read_text().splitlines() if ln.strip() and not ln.lstrip().startswith("#")]


def test_environment_pins_every_direct_dependency_exactly():
    files = [p for p in (ROOT / "environment.txt", ROOT / "environment-dev.txt", ROOT / "environment-hub.txt")
             if p.exists()]
    names = set()
    for f in files:
        for ln in _pinned_lines(f):
            if ln.split("#")[0].strip() in ("-e .", "-r environment.txt", "-r environment-hub.txt"):
                continue
            ln = ln.split("#")[0].strip()
            assert re.match(r"^[A-Za-z0-9_.\-\[\]]+==[0-9][^\s;]*(\s*;.*)?$", ln), f"{f.name}: not pinned with ==: {ln}"
            names.add(ln.split("==")[0].lower())
    for required in ("jupyterlab", "ipywidgets", "numpy", "scipy", "sympy", "matplotlib", "nbgrader", "pytest",
                     "nbval", "filterpy", "pooch"):
        assert required in names
    assert "-e ." in _pinned_lines(ROOT / "environment.txt")


def test_environment_report_names_the_fix(tmp_path):
    from course_lib._environment import environment_report

    env = tmp_path / "environment.txt"
    env.write_text("numpy==0.0.1\nsurely-not-installed-pkg==1.0\n")
    text = environment_report(env)
    assert "numpy" in text and "0.0.1" in text and "surely-not-installed-pkg is missing" in text
    assert "python3 course.py lab" in text and "pip install -r environment.txt" in text


# --- the rules can fail: each forbidden arrow, planted in a copy, is caught ------------------------

@pytest.fixture()
def tree(tmp_path):
    """A copy of the library, notebooks, benchmarks and tests to plant violations in."""
    root = tmp_path / "kit"
    shutil.copytree(PKG, root / "course_lib", ignore=shutil.ignore_patterns("__pycache__"))
    for folder in ("notebooks", "benchmarks", "tools", "tests", "solutions"):
        if (ROOT / folder).exists():
            shutil.copytree(ROOT / folder, root / folder,
                            ignore=shutil.ignore_patterns("__pycache__", "*.ipynb_checkpoints", "e2e"))
    return root


def _append(path: Path, text: str):
    path.write_text(path.read_text(encoding="utf-8") + "\n" + text + "\n", encoding="utf-8")


def test_planted_model_importing_an_estimator_is_caught(tree):
    _append(tree / "course_lib" / "gnss.py", "from . import kalman  # planted")
    assert any("gnss (floor 2) imports kalman" in p for p in floor_problems(tree / "course_lib"))


def test_planted_unclassified_module_importing_data_is_caught(tree):
    (tree / "course_lib" / "helpers_new.py").write_text("from . import datasets\n")
    _append(tree / "course_lib" / "lsq.py", "from . import helpers_new  # planted")
    found = floor_problems(tree / "course_lib")
    assert any("'helpers_new' is on no floor" in p for p in found)
    assert any("lsq.py" in p and "helpers_new, which is on no floor" in p for p in found)


def test_planted_violation_inside_a_sub_package_is_caught(tree):
    sub = tree / "course_lib" / "fgo"
    sub.mkdir(exist_ok=True)
    (sub / "__init__.py").touch()
    (sub / "planted.py").write_text("from .. import studies\nfrom ..plots import COLORS\n")
    found = floor_problems(tree / "course_lib")
    assert any("fgo/planted.py" in p and "studies" in p for p in found)
    assert any("fgo/planted.py" in p and "side wing" in p for p in found)


def test_planted_gui_import_in_a_floor_module_is_caught(tree):
    _append(tree / "course_lib" / "optim.py", "import matplotlib.pyplot as plt  # planted")
    assert any("optim.py" in p and "matplotlib" in p for p in floor_problems(tree / "course_lib"))


def test_planted_import_cycle_is_caught(tree):
    _append(tree / "course_lib" / "geodesy.py", "from . import gnss  # planted")
    _append(tree / "course_lib" / "gnss.py", "from . import geodesy  # planted")
    assert any("geodesy" in p and "gnss" in p for p in cycle_problems(tree / "course_lib"))


def test_planted_lazy_cycle_inside_a_function_is_caught(tree):
    """A lazy re-export (an import inside a function) closes a cycle as soon as it has run."""
    _append(tree / "course_lib" / "geodesy.py", "def _planted():\n    from . import gnss\n    return gnss")
    assert any("geodesy" in p and "gnss" in p for p in cycle_problems(tree / "course_lib"))


def test_planted_import_module_cycle_is_caught(tree):
    _append(tree / "course_lib" / "robust.py",
            "def _planted():\n    import importlib\n    return importlib.import_module('course_lib.optim')")
    _append(tree / "course_lib" / "optim.py", "from . import robust as _planted_robust")
    assert any("robust" in p and "optim" in p for p in cycle_problems(tree / "course_lib"))


def test_planted_cycle_between_files_of_one_package_is_caught(tree):
    """Each file of a package counts on its own: two files of datasets/ importing each other is a cycle."""
    _append(tree / "course_lib" / "datasets" / "rinex.py", "from .tst import *  # planted")
    _append(tree / "course_lib" / "datasets" / "tst.py", "def _planted():\n    from . import rinex\n    return rinex")
    assert any("datasets.rinex" in p and "datasets.tst" in p for p in cycle_problems(tree / "course_lib"))


@pytest.mark.parametrize("where,code", [
    ("course_lib/kalman.py", "from .gnss import _planted_private"),
    ("course_lib/kalman.py", "from . import gnss as _g\nx = _g._planted_private"),
    ("benchmarks/planted.py", "from course_lib import plots\nplots._planted_private()"),
    ("tests/test_planted.py", "import course_lib.fgo as fgo\nfgo.layout._planted_private"),
    ("course_lib/gnss_ins.py", "def planted(kf):\n    return kf._planted_private(1)"),
    ("benchmarks/planted.py", "def planted(res):\n    return res._planted_private"),
])
def test_planted_private_name_across_a_border_is_caught(tree, where, code):
    path = tree / where
    path.parent.mkdir(parents=True, exist_ok=True)
    if path.exists():
        _append(path, code)
    else:
        path.write_text(code + "\n")
    assert any("_planted_private" in p for p in private_name_problems(tree))


def test_planted_private_name_in_a_notebook_is_caught(tree):
    nb = {"cells": [{"cell_type": "code", "metadata": {}, "outputs": [], "execution_count": 1,
                     "source": ["%matplotlib inline\n", "from course_lib import datasets\n",
                                "t = datasets._planted_private([0])\n"]}],
          "metadata": {}, "nbformat": 4, "nbformat_minor": 5}
    (tree / "notebooks" / "99_planted.ipynb").write_text(json.dumps(nb))
    assert any("99_planted" in p and "_planted_private" in p for p in private_name_problems(tree))


def test_a_module_s_own_test_may_use_its_internals(tree):
    (tree / "tests" / "test_optim_internal.py").write_text("from course_lib import optim\noptim._planted\n")
    (tree / "tests" / "test_optim.py").write_text("from course_lib import optim\noptim._planted_own\n")
    found = private_name_problems(tree)
    assert any("test_optim_internal" in p for p in found) and not any("_planted_own" in p for p in found)


def test_planted_long_module_and_function_are_caught(tree):
    body = "\n".join(f"    x{i} = {i}" for i in range(MAX_FUNCTION_LINES + 5))
    (tree / "course_lib" / "lsq.py").write_text((tree / "course_lib" / "lsq.py").read_text()
                                                + f"\n\ndef planted_long():\n{body}\n" + "\n" * MAX_MODULE_LINES)
    found = size_problems(tree / "course_lib")
    assert any("planted_long()" in p for p in found) and any("lsq.py has" in p for p in found)


# --- packaging: what the library imports is what pyproject.toml declares ----------------------------

# import name -> distribution name, where they differ
_DIST_OF = {"IPython": "ipython"}


def third_party_imports(pkg: Path) -> set[str]:
    """Top-level names of the non-standard-library packages the library imports (anywhere in a file)."""
    names = set()
    for path in library_files(pkg) + [pkg / "__init__.py"]:
        for name, _, _ in imports_of(pkg, path):
            top = name.split(".")[0]
            if top != "course_lib" and top not in sys.stdlib_module_names:
                names.add(top)
    return names


def test_pyproject_declares_every_package_the_library_imports():
    """A plain `pip install .` must give a working course_lib (datasets.fetch needs pooch and requests)."""
    import tomllib

    project = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]
    deps = project["dependencies"] + [d for extra in project.get("optional-dependencies", {}).values() for d in extra]
    declared = {re.split(r"[<>=!~;\[ ]", d, maxsplit=1)[0].strip().lower() for d in deps}
    missing = sorted(n for n in third_party_imports(PKG) if _DIST_OF.get(n, n).lower() not in declared)
    assert missing == [], f"course_lib imports {missing}, which pyproject.toml does not declare"
