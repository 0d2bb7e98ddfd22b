"""The kernels' import graph: every module imports alone, and no module imports one that
imports it back (docs/design.md, section 1: layering)."""

import ast
import subprocess
import sys
from pathlib import Path

import pytest

KERNELS = Path(__file__).resolve().parents[1] / "kernels"
MODULES = sorted(p.stem for p in KERNELS.glob("*.py") if p.stem != "__init__")


def kernel_imports(path: Path) -> set:
    """Kernel modules a kernels/ file imports anywhere (module level or inside functions)."""
    names = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.ImportFrom):
            if node.level == 1:
                names |= ({node.module.split(".")[0]} if node.module
                          else {alias.name for alias in node.names})
            elif node.level == 0 and (node.module or "").startswith("railsweep.kernels"):
                parts = node.module.split(".")
                names |= {parts[2]} if len(parts) > 2 else {a.name for a in node.names}
        elif isinstance(node, ast.Import):
            names |= {a.name.split(".")[2] for a in node.names
                      if a.name.startswith("railsweep.kernels.")}
    return {name for name in names if name in MODULES and name != path.stem}


def import_cycles() -> list:
    """Sets of kernel modules that reach each other through imports (strongly connected
    components of more than one module, Tarjan's algorithm)."""
    graph = {m: kernel_imports(KERNELS / f"{m}.py") for m in MODULES}
    index, low, stack, on_stack, found = {}, {}, [], set(), []

    def visit(node):
        index[node] = low[node] = len(index)
        stack.append(node)
        on_stack.add(node)
        for other in graph[node]:
            if other not in index:
                visit(other)
                low[node] = min(low[node], low[other])
            elif other in on_stack:
                low[node] = min(low[node], index[other])
        if low[node] == index[node]:
            component = set()
            while True:
                member = stack.pop()
                on_stack.discard(member)
                component.add(member)
                if member == node:
                    break
            if len(component) > 1:
                found.append(component)

    for module in MODULES:
        if module not in index:
            visit(module)
    return found


def test_import_cycles__finds_a_cycle_written_into_the_graph(tmp_path, monkeypatch):
    """The check itself: two files that import each other (one inside a function) are a cycle."""
    (tmp_path / "first.py").write_text("from .second import thing\n")
    (tmp_path / "second.py").write_text("def f():\n    from .first import thing\n")
    monkeypatch.setattr(sys.modules[__name__], "KERNELS", tmp_path)
    monkeypatch.setattr(sys.modules[__name__], "MODULES", ["first", "second"])
    assert import_cycles() == [{"first", "second"}]


def test_kernel_modules__have_no_import_cycle():
    assert import_cycles() == []


def test_simulation_and_reference__do_not_import_each_other():
    assert "reference" not in kernel_imports(KERNELS / "simulation.py")
    assert "solve" not in kernel_imports(KERNELS / "simulation.py")
    assert "solve" not in kernel_imports(KERNELS / "reference.py")


@pytest.mark.parametrize("module", MODULES)
def test_kernel_module__imports_alone_in_a_fresh_interpreter(module):
    done = subprocess.run([sys.executable, "-c", f"import railsweep.kernels.{module}"],
                          capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr.strip().splitlines()[-1:]


def private_uses(paths) -> list:
    """(file, name) for every underscore name a module takes from another railsweep module:
    ``from .x import _name`` or ``alias._name`` on an imported module."""
    found = []
    for path in paths:
        tree = ast.parse(path.read_text())
        modules = set()
        for node in ast.walk(tree):
            if isinstance(node, ast.ImportFrom) and (node.level >= 1 or
                                                     (node.module or "").startswith("railsweep")):
                for alias in node.names:
                    modules.add(alias.asname or alias.name)
                    if alias.name.startswith("_") and not alias.name.startswith("__"):
                        found.append((path.name, alias.name))
            elif isinstance(node, ast.Import):
                for alias in node.names:
                    if alias.name.startswith("railsweep"):
                        modules.add(alias.asname or alias.name.split(".")[0])
        for node in ast.walk(tree):
            if isinstance(node, ast.Attribute) and isinstance(node.value, ast.Name) \
                    and node.value.id in modules and node.attr.startswith("_") \
                    and not node.attr.startswith("__"):
                found.append((path.name, f"{node.value.id}.{node.attr}"))
    return found


def test_private_uses__finds_an_underscore_import_and_attribute(tmp_path):
    (tmp_path / "user.py").write_text("from .other import _hidden\nfrom . import other as o\n"
                                      "x = o._secret\n")
    assert private_uses([tmp_path / "user.py"]) == [("user.py", "_hidden"), ("user.py", "o._secret")]


def test_no_module_uses_another_modules_underscore_names():
    pipeline = KERNELS.parent / "pipeline"
    paths = sorted(KERNELS.glob("*.py")) + sorted(pipeline.glob("*.py"))
    assert private_uses(paths) == []
