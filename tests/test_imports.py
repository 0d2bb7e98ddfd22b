"""The import graphs of kernels/ and pipeline/: every module imports alone, no module imports one
that imports it back, and pipeline modules import each other at module level (docs/design.md,
section 1: layering)."""

import ast
import os
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
KERNELS = ROOT / "kernels"
PIPELINE = ROOT / "pipeline"


def modules_of(package: Path) -> list:
    """The modules of a package: its files and its subpackages (a subpackage, e.g.
    ``pipeline/store/``, counts as one module of its parent; its own files form a package)."""
    return sorted([p.stem for p in package.glob("*.py") if p.stem != "__init__"]
                  + [p.parent.name for p in package.glob("*/__init__.py")])


def files_of(package: Path, module: str) -> list:
    """The files of one module of a package: ``module.py``, or every file of a subpackage."""
    path = package / f"{module}.py"
    return [path] if path.exists() else sorted((package / module).glob("*.py"))


MODULES = modules_of(KERNELS)
PIPELINE_MODULES = modules_of(PIPELINE)


def _type_checking_nodes(tree) -> set:
    """ids of the nodes inside ``if TYPE_CHECKING:`` blocks (annotations only, never run)."""
    inside = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.If) and "TYPE_CHECKING" in ast.unparse(node.test):
            inside |= {id(sub) for sub in ast.walk(node)}
    return inside


def sibling_imports(path: Path, modules=None, local_only: bool = False) -> set:
    """Modules of its own package (kernels/ or pipeline/) a file imports anywhere (module level
    or inside functions; not under ``if TYPE_CHECKING:``), or only inside functions. ``path``
    may be a subpackage's directory (the imports of all its files from their parent package)."""
    root = path.parent
    modules = modules_of(root) if modules is None else modules
    if path.is_dir():   # a subpackage: its files' imports from the parent package (level 2)
        return set().union(*(_file_imports(file, path.parent, modules, local_only, 2)
                             for file in sorted(path.glob("*.py")))) - {path.name}
    return _file_imports(path, root, modules, local_only, 1)


def _file_imports(path: Path, root: Path, modules, local_only: bool, level: int) -> set:
    """The modules of ``root`` that one file imports (relative imports of ``level`` dots, or
    absolute ``railsweep.<root>.<module>``)."""
    package = root.name
    tree = ast.parse(path.read_text())
    skip = _type_checking_nodes(tree)
    if local_only:
        skip |= {id(node) for node in tree.body}
    names = set()
    for node in ast.walk(tree):
        if id(node) in skip:
            continue
        if isinstance(node, ast.ImportFrom):
            if node.level == level:
                names |= ({node.module.split(".")[0]} if node.module
                          else {alias.name for alias in node.names})
            elif node.level == 0 and (node.module or "").startswith(f"railsweep.{package}"):
                parts = node.module.split(".")
                names |= {parts[2]} if len(parts) > 2 else {a.name for a in node.names}
        elif isinstance(node, ast.Import):
            names |= {a.name.split(".")[2] for a in node.names
                      if a.name.startswith(f"railsweep.{package}.")}
    return {name for name in names if name in modules and name != path.stem}


def module_imports(package: Path, module: str, modules=None, local_only: bool = False) -> set:
    """Modules of ``package`` one of its modules (a file or a subpackage) imports."""
    path = package / f"{module}.py"
    return sibling_imports(path if path.exists() else package / module, modules, local_only)


def kernel_imports(path: Path) -> set:
    """Kernel modules a kernels/ file imports anywhere (module level or inside functions)."""
    return sibling_imports(path, MODULES)


def import_cycles(package: Path | None = None, modules=None) -> list:
    """Sets of modules of one package that reach each other through imports (strongly
    connected components of more than one module, Tarjan's algorithm)."""
    package = KERNELS if package is None else package
    modules = (MODULES if package == KERNELS else modules_of(package)) if modules is None \
        else modules
    graph = {m: module_imports(package, m, modules) for m in modules}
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

    for module in modules:
        if module not in index:
            visit(module)
    return found


def test_import_cycles__finds_a_cycle_written_into_the_graph(tmp_path, monkeypatch):
    """The check itself: two files that import each other (one inside a function) are a cycle."""
    (tmp_path / "first.py").write_text("from .second import thing\n")
    (tmp_path / "second.py").write_text("def f():\n    from .first import thing\n")
    (tmp_path / "third.py").write_text("from typing import TYPE_CHECKING\n"
                                       "if TYPE_CHECKING:\n    from .first import thing\n")
    (tmp_path / "fourth.py").write_text("from .third import thing\n")
    assert import_cycles(tmp_path) == [{"first", "second"}]   # TYPE_CHECKING: not an import
    assert sibling_imports(tmp_path / "second.py", local_only=True) == {"first"}
    assert sibling_imports(tmp_path / "first.py", local_only=True) == set()


def test_kernel_modules__have_no_import_cycle():
    assert import_cycles() == []


def test_pipeline_modules__have_no_import_cycle():
    assert import_cycles(PIPELINE) == []


# The pipeline's layers along its data flow (docs/design.md, section 1): a module imports only
# modules of its own layer or of the layers before it.
PIPELINE_LAYERS = (
    ("leaves", ("errors", "faults", "variables", "statistics")),
    ("spec", ("spec", "validation")),                         # the study's types, one-value checks
    ("build", ("model", "build", "identity")),                # tables -> kernel inputs, identity
    ("space", ("space",)),                                    # the run grid and its batches
    ("parse", ("study",)),                                    # a study file -> StudySpec
    ("store", ("store",)),                                    # Zarr layout, lock, writes, verify
    ("execute", ("execute",)),                                # runs, plan, adaptive stop
    ("report", ("report",)),                                  # a store -> report, export, diff
    ("checks", ("checks",)),                                  # irregularity, track, stability
    ("cli", ("cli",)),
)
SUBPACKAGES = sorted(p.parent.name for p in PIPELINE.glob("*/__init__.py"))
LAYER_OF = {module: k for k, (_, modules) in enumerate(PIPELINE_LAYERS) for module in modules}


def test_pipeline_layers__name_every_module_once():
    named = [m for _, modules in PIPELINE_LAYERS for m in modules]
    assert sorted(named) == sorted(set(named)) == PIPELINE_MODULES


@pytest.mark.parametrize("module", PIPELINE_MODULES)
def test_pipeline_module__imports_only_its_own_or_earlier_layers(module):
    later = {other: PIPELINE_LAYERS[LAYER_OF[other]][0]
             for other in module_imports(PIPELINE, module)
             if LAYER_OF[other] > LAYER_OF[module]}
    assert later == {}, f"{module} ({PIPELINE_LAYERS[LAYER_OF[module]][0]}) imports {later}"


def test_store__never_imports_the_study_parser():
    parser = set(PIPELINE_LAYERS[[n for n, _ in PIPELINE_LAYERS].index("parse")][1])
    assert module_imports(PIPELINE, "store") & parser == set()


@pytest.mark.parametrize("package", SUBPACKAGES)
def test_pipeline_package__has_no_import_cycle_among_its_modules(package):
    assert len(modules_of(PIPELINE / package)) > 1
    assert import_cycles(PIPELINE / package) == []


@pytest.mark.parametrize("package", SUBPACKAGES)
def test_pipeline_package__imports_its_own_modules_at_module_level(package):
    root = PIPELINE / package
    local = {path.name: sibling_imports(path, local_only=True)
             for path in sorted(root.glob("*.py"))}
    assert {name: found for name, found in local.items() if found} == {}


@pytest.mark.parametrize("module", [m for m in PIPELINE_MODULES if m != "cli"])
def test_pipeline_module__imports_its_siblings_at_module_level(module):
    """Only the CLI's dispatch imports pipeline modules inside functions (so that
    ``railsweep --help`` stays quick); every other module says what it needs at its top."""
    assert module_imports(PIPELINE, module, local_only=True) == set()


def test_simulation_and_reference__do_not_import_each_other():
    assert "reference" not in kernel_imports(KERNELS / "simulation.py")
    assert "solve" not in kernel_imports(KERNELS / "simulation.py")
    assert "solve" not in kernel_imports(KERNELS / "reference.py")


# Each module imported with no railsweep module loaded before it (third-party libraries stay
# loaded between modules: what is checked is that a module names every railsweep module it uses).
IMPORT_EACH_ALONE = """
import importlib, sys
failed = []
for name in sys.argv[1:]:
    for loaded in [m for m in sys.modules if m == "railsweep" or m.startswith("railsweep.")]:
        del sys.modules[loaded]
    try:
        importlib.import_module(name)
    except Exception as error:
        failed.append(f"{name}: {type(error).__name__}: {error}")
print("\\n".join(failed))
"""


@pytest.mark.parametrize("package", ["kernels", "pipeline"])
def test_every_module__imports_alone(package):
    names = [f"railsweep.{package}.{m}" for m in modules_of(ROOT / package)]
    names += [f"railsweep.{package}.{sub.parent.name}.{m}"   # the modules of its subpackages
              for sub in sorted((ROOT / package).glob("*/__init__.py"))
              for m in modules_of(sub.parent)]
    done = subprocess.run([sys.executable, "-c", IMPORT_EACH_ALONE, *names],
                          capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr.strip().splitlines()[-1:]
    assert done.stdout.strip() == ""


def test_import_each_alone__reports_a_module_that_cannot_import(tmp_path):
    """The check itself: a module importing a name its sibling does not have is reported."""
    (tmp_path / "broken.py").write_text("from railsweep.kernels.names import no_such_name\n")
    done = subprocess.run([sys.executable, "-c", IMPORT_EACH_ALONE, "broken",
                           "railsweep.kernels.names"], capture_output=True, text=True,
                          timeout=300, cwd=tmp_path,
                          env={**os.environ, "PYTHONPATH": str(tmp_path)})
    lines = done.stdout.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("broken: ImportError:")
    assert "no_such_name" in lines[0]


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
    paths = sorted(KERNELS.glob("*.py")) + sorted(PIPELINE.glob("**/*.py"))
    assert private_uses(paths) == []


# A user's one run (README, issue 29): `from railsweep.kernels import presets, simulate`, a
# preset track and vehicle, simulate(), to_xarray(). Each step loads only what it uses: the
# import and the presets NumPy and Numba (Numba itself imports SciPy's top package, which is
# light); the run SciPy's sparse matrices and solver for the static equilibrium (and, with
# Hertz, scipy.optimize / scipy.special for the Hertz constant and the start of the Newton
# solve); xarray (with pandas, and dask when it is installed) only to_xarray, which adds no
# part of SciPy beyond xarray's own (its low pass and spectrum are railsweep.kernels.filters', not scipy.signal's,
# which took about 0.5 s to import: issue 29); the lateral kernel's and the reference solver's
# SciPy parts only their runs.
ONE_RUN = """
import sys
def loaded(names):
    return sorted(name for name in names if name in sys.modules)
LATER = ("scipy.sparse", "scipy.optimize", "scipy.special", "scipy.interpolate",
         "scipy.integrate", "scipy.signal", "scipy.linalg", "xarray", "pandas", "dask")
from railsweep.kernels import presets, simulate
track = presets.track("ballasted_uic60", length=30.0)
vehicle = presets.vehicle("quarter_bogie")
print("import", loaded(LATER))
result = simulate(track, vehicle, speed=30.0, contact="hertz", evaluation_length=5.0)
print("simulate", loaded(LATER), result.ok)
from railsweep import kernels
dispatchers = sorted({f"{function.py_func.__module__.rsplit('.', 1)[-1]}.{function.__name__}"
                      for module, value in vars(kernels).items() if module in kernels._SUBMODULES
                      for function in vars(value).values()
                      if type(function).__name__ == "CPUDispatcher" and function.signatures})
print("dispatchers", dispatchers)
import xarray   # xarray's own first use (dask.array imports scipy.fftpack)
xarray.Variable(("x",), [0.0])
before = set(sys.modules)
result.to_xarray()
print("to_xarray", sorted(name for name in set(sys.modules) - before
                          if name.startswith("scipy") and name.count(".") == 1))
"""


def one_run_report() -> dict:
    done = subprocess.run([sys.executable, "-c", ONE_RUN], capture_output=True, text=True,
                          timeout=600)
    assert done.returncode == 0, done.stderr.strip().splitlines()[-3:]
    return {line.split(" ", 1)[0]: line.split(" ", 1)[1] for line in done.stdout.splitlines()}


@pytest.fixture(scope="module")
def one_run():
    return one_run_report()


def test_kernels_and_presets__import_neither_scipy_parts_nor_xarray(one_run):
    assert one_run["import"] == "[]"


def test_simulate__loads_only_the_sparse_static_solve_and_hertz_parts_of_scipy(one_run):
    assert one_run["simulate"] == ("['scipy.linalg', 'scipy.optimize', 'scipy.sparse', "
                                   "'scipy.special'] True")


def test_to_xarray__loads_no_part_of_scipy(one_run):
    assert one_run["to_xarray"] == "[]"


def test_store_and_cli__import_neither_numba_nor_scipy_nor_xarray():
    # `railsweep status` / `--help` start in well under a second (issue 16) because the store
    # and the command line load none of them; the store's layout reads constants of the lateral
    # summaries, whose filters keep their Numba recursion in kernels/cascade.py for this reason
    code = ("import sys, railsweep.pipeline.store, railsweep.pipeline.cli, railsweep.kernels.filters; "
            "print(sorted(m for m in ('numba', 'scipy', 'xarray', 'dask', 'pandas') "
            "if m in sys.modules))")
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                          timeout=120)
    assert done.returncode == 0, done.stderr.strip().splitlines()[-3:]
    assert done.stdout.strip() == "[]"


# the Numba functions a plain Hertz run calls from Python, each loaded from the cache at its
# first call: the integrator (~60 ms: its library is large) and the set-up kernels it needs
# (3-8 ms each; the first load of a process also pays Numba's one-time target set-up, ~0.2 s).
# 9: run_smw and 8 set-up kernels (the assembly evaluates the shape functions through their
# Python functions, elements.beam_shape4.py_func and its siblings, loading none)
PLAIN_RUN_DISPATCHERS = 9


def test_plain_run__calls_few_compiled_functions_from_python(one_run):
    names = ast.literal_eval(one_run["dispatchers"])
    assert "integrate.run_smw" in names
    assert len(names) <= PLAIN_RUN_DISPATCHERS, names


# A vertical study's `railsweep run` (a cell of 2 realisations run in the command: the batched
# path, the cost probes of its time estimate) loads none of the lateral kernels: they import
# SciPy's interpolate, optimize and integrate (about 0.5 s in each process's first batch); nor
# scipy.stats (about 0.5 s), which only the statistics of reports and adaptive studies use
VERTICAL_STUDY = """
[study]
name = "vertical"
[model]
contact = "hertz"
evaluation_length = 2.0
run_in = 1.0
boundary = 2.0
[model.track]
preset = "ballasted_uic60"
[model.vehicle]
preset = "quarter_bogie"
[axes]
speed_kmh = [100.0]
[monte_carlo]
realisations = 2
seed = 1
psd = "german_low"
band_m = [3.0, 25.0]
dx_m = 0.05
[outputs]
store = "{store}"
[execution]
workers = 1
"""
LATERAL_MODULES = ("railsweep.kernels.coupling", "railsweep.kernels.lateral_run",
                   "railsweep.kernels.creep", "railsweep.kernels.wheelset", "scipy.stats")


def test_vertical_study_run__loads_no_lateral_kernel(tmp_path):
    study = tmp_path / "vertical.toml"
    study.write_text(VERTICAL_STUDY.format(store=(tmp_path / "v.zarr").as_posix()))
    code = ("import sys\nfrom railsweep.pipeline.cli import main\n"
            f"assert main(['run', {str(study)!r}, '--no-progress']) == 0\n"
            f"print(sorted(m for m in {LATERAL_MODULES!r} if m in sys.modules))")
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                          timeout=600, cwd=tmp_path)
    assert done.returncode == 0, done.stderr.strip().splitlines()[-3:]
    assert done.stdout.strip().splitlines()[-1] == "[]"
