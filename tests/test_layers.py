"""The import layers of ``src/neurotrack``: imports point down only, none hides in a function.

``LAYERS`` below is the one table of the layers (the README's developer section draws it). The
checker is a handful of pure functions over the parsed source, so the tests at the bottom can feed
it a deliberately bad tree (the back-edges of issue 10) and show that each one is reported.

Rules checked on the real tree:

- every module has a layer, and every entry of the table places at least one module;
- no import points to a higher layer, whether at module level or inside a function;
- no cycle among the module-level imports (a strongly connected set of more than one module);
- no import inside a function, except of an optional extra (``OPTIONAL_EXTRAS``); the CLI and
  the package root's lazy ``__getattr__`` may also defer imports of the layers below them, so
  that ``neurotrack list``, ``show`` and ``validate`` never load numba.
"""

from __future__ import annotations

import ast
from collections.abc import Iterable, Mapping
from dataclasses import dataclass
from pathlib import Path

SRC = Path(__file__).resolve().parents[1] / "src"
PACKAGE = "neurotrack"

# Module name (or "package.*": the package and everything below it) -> layer, bottom to top.
LAYERS: dict[str, int] = {
    # L0: records, integer codes and kind registries; the log layout; atomic file I/O.
    "neurotrack.params": 0,
    "neurotrack.layout": 0,
    "neurotrack.atomic": 0,
    "neurotrack.errors": 0,
    # L1: the per-equation numba kernels.
    "neurotrack.model": 1,
    "neurotrack.actuators": 1,
    "neurotrack.reference": 1,
    "neurotrack.sensors": 1,
    "neurotrack.wheel_sensors": 1,
    "neurotrack.rng": 1,
    "neurotrack.elementary": 1,
    "neurotrack.lend": 1,
    "neurotrack.metrics": 1,
    "neurotrack.control.*": 1,
    "neurotrack.estimation.*": 1,
    "neurotrack.plants.*": 1,
    # L2: the scenario schema, presets, overrides, errors, TOML writer, reference doc.
    "neurotrack.scenario.*": 2,
    # L3: the compiled closed loop.
    "neurotrack.loop": 3,
    # L4: scenario -> kernel records, one run, many runs, the run record.
    "neurotrack.lowering": 4,
    "neurotrack.simulate": 4,
    "neurotrack.tracker": 4,
    "neurotrack.batch": 4,
    "neurotrack.result": 4,
    # L5: several runs compared, Monte Carlo and sweeps.
    "neurotrack.compare": 5,
    "neurotrack.replay": 5,
    "neurotrack.experiments.*": 5,
    # L6: figures and animation.
    "neurotrack.plots.*": 6,
    "neurotrack.animation": 6,
    "neurotrack.render": 6,
    # L6 too: the Gymnasium environment (the loop in stretches; render by the animation).
    "neurotrack.gym": 6,
    # L7: run, comparison, Monte Carlo and sweep directories (files and figures).
    "neurotrack.io.*": 7,
    "neurotrack.outputs": 7,
    # L8: the command line, and the package root (a lazy facade over the layers).
    "neurotrack.cli": 8,
    "neurotrack": 8,
}

# Optional extras: imported where they are used, so the package works without them.
OPTIONAL_EXTRAS = frozenset(
    {"mujoco", "dask", "distributed", "pyarrow", "pandas", "osqp", "optuna", "rosbags", "gymnasium"}
)

# Modules allowed to defer imports of lower neurotrack layers into functions: module -> the
# functions allowed to (None: any function). The CLI defers the compiled layers so that
# list/show/validate never import numba; the package root resolves its public names lazily.
DEFERRING: dict[str, frozenset[str] | None] = {
    "neurotrack.cli": None,
    "neurotrack": frozenset({"__getattr__"}),
}

# The modules of the target layout (issue 10); each must be placed by LAYERS.
EXPECTED_MODULES = (
    "neurotrack",
    "neurotrack.params",
    "neurotrack.layout",
    "neurotrack.atomic",
    "neurotrack.model",
    "neurotrack.reference",
    "neurotrack.sensors",
    "neurotrack.metrics",
    "neurotrack.control",
    "neurotrack.estimation",
    "neurotrack.plants",
    "neurotrack.scenario",
    "neurotrack.loop",
    "neurotrack.lowering",
    "neurotrack.simulate",
    "neurotrack.batch",
    "neurotrack.result",
    "neurotrack.compare",
    "neurotrack.experiments",
    "neurotrack.plots",
    "neurotrack.animation",
    "neurotrack.render",
    "neurotrack.io",
    "neurotrack.cli",
)


@dataclass(frozen=True)
class Import:
    """One ``import`` or ``from ... import`` statement, resolved to the module it loads.

    ``target`` is the dotted module name: ``import a.b`` -> ``a.b``; ``from a import b`` ->
    ``a.b`` when that is a module of the tree, else ``a``; relative imports are made absolute.
    ``function`` is the enclosing function's qualified
    name, or None for an import executed when the module is (module level, class bodies,
    ``if TYPE_CHECKING`` and ``try`` blocks included).
    """

    importer: str
    target: str
    line: int
    function: str | None = None

    def where(self) -> str:
        inside = f" in {self.function}()" if self.function else ""
        return f"{self.importer}:{self.line}{inside}"


def modules(src_root: Path, package: str = PACKAGE) -> dict[str, Path]:
    """Every module of ``src_root/package``: dotted name -> file (``__init__.py`` for a package)."""
    found = {}
    for path in sorted((src_root / package).rglob("*.py")):
        parts = path.relative_to(src_root).with_suffix("").parts
        if parts[-1] == "__init__":
            parts = parts[:-1]
        found[".".join(parts)] = path
    return found


class _Collector(ast.NodeVisitor):
    def __init__(self, module: str, is_package: bool, known: set[str]) -> None:
        self.module = module
        self.package = module if is_package else module.rpartition(".")[0]
        self.known = known
        self.scope: list[str] = []
        self.functions = 0
        self.found: list[Import] = []

    def _add(self, target: str, node: ast.stmt) -> None:
        function = ".".join(self.scope) if self.functions else None
        self.found.append(Import(self.module, target, node.lineno, function))

    def _scoped(self, node: ast.AST, is_function: bool) -> None:
        self.scope.append(getattr(node, "name", "<lambda>"))
        self.functions += is_function
        self.generic_visit(node)
        self.functions -= is_function
        self.scope.pop()

    def visit_FunctionDef(self, node: ast.FunctionDef) -> None:
        self._scoped(node, True)

    def visit_AsyncFunctionDef(self, node: ast.AsyncFunctionDef) -> None:
        self._scoped(node, True)

    def visit_Lambda(self, node: ast.Lambda) -> None:
        self._scoped(node, True)

    def visit_ClassDef(self, node: ast.ClassDef) -> None:
        self._scoped(node, False)

    def visit_Import(self, node: ast.Import) -> None:
        for alias in node.names:
            self._add(alias.name, node)

    def visit_ImportFrom(self, node: ast.ImportFrom) -> None:
        if node.level:
            base = self.package.split(".")
            base = base[: len(base) - (node.level - 1)]
            source = ".".join([*base, node.module] if node.module else base)
        else:
            source = node.module or ""
        if not self._is_internal(source):
            self._add(source, node)
            return
        # `from pkg import name` loads pkg.name when that is a module, else just pkg.
        targets = {
            f"{source}.{a.name}" if f"{source}.{a.name}" in self.known else source
            for a in node.names
        }
        for target in sorted(targets):
            self._add(target, node)

    def _is_internal(self, name: str) -> bool:
        top = self.module.partition(".")[0]
        return name == top or name.startswith(f"{top}.")


def imports(src_root: Path, package: str = PACKAGE) -> list[Import]:
    """Every import statement of every module, module level and inside functions."""
    tree = modules(src_root, package)
    known = set(tree)
    found: list[Import] = []
    for name, path in tree.items():
        collector = _Collector(name, path.name == "__init__.py", known)
        collector.visit(ast.parse(path.read_text(encoding="utf-8"), filename=str(path)))
        found.extend(collector.found)
    return found


def edges(src_root: Path, package: str = PACKAGE) -> list[Import]:
    """The imports of one neurotrack module by another (the package's import graph)."""
    return [
        i
        for i in imports(src_root, package)
        if i.target == package or i.target.startswith(f"{package}.")
    ]


def layer_of(module: str, layers: Mapping[str, int]) -> int | None:
    """The module's layer: its own entry, else the longest ``package.*`` entry above it."""
    if module in layers:
        return layers[module]
    parts = module.split(".")
    for end in range(len(parts), 0, -1):
        layer = layers.get(".".join(parts[:end]) + ".*")
        if layer is not None:
            return layer
    return None


def unplaced(names: Iterable[str], layers: Mapping[str, int]) -> list[str]:
    """The modules the table gives no layer."""
    return sorted(name for name in names if layer_of(name, layers) is None)


def stale(names: Iterable[str], layers: Mapping[str, int]) -> list[str]:
    """The entries of the table that place no module (a module renamed or removed)."""
    names = list(names)
    return sorted(
        entry for entry in layers if not any(layer_of(name, {entry: 0}) == 0 for name in names)
    )


def violations(graph: Iterable[Import], layers: Mapping[str, int]) -> list[str]:
    """Every import of a module from a higher layer, or of a module without a layer."""
    found = []
    for edge in graph:
        low, high = layer_of(edge.importer, layers), layer_of(edge.target, layers)
        if high is None or (low is not None and high > low):
            shown = "no layer" if high is None else f"layer {high}"
            found.append(
                f"{edge.importer} (layer {low}) imports {edge.target} ({shown}) at {edge.where()}"
            )
    return found


def cycles(graph: Iterable[Import]) -> list[list[str]]:
    """The strongly connected sets of more than one module, over module-level imports only.

    Tarjan's algorithm; each set is sorted, and the sets are sorted by their first module.
    """
    successors: dict[str, set[str]] = {}
    for edge in graph:
        if edge.function is None and edge.importer != edge.target:
            successors.setdefault(edge.importer, set()).add(edge.target)
            successors.setdefault(edge.target, set())
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on_stack: set[str] = set()
    found: list[list[str]] = []

    def visit(node: str) -> None:
        index[node] = low[node] = len(index)
        stack.append(node)
        on_stack.add(node)
        for succ in sorted(successors[node]):
            if succ not in index:
                visit(succ)
                low[node] = min(low[node], low[succ])
            elif succ in on_stack:
                low[node] = min(low[node], index[succ])
        if low[node] == index[node]:
            component = []
            while True:
                member = stack.pop()
                on_stack.discard(member)
                component.append(member)
                if member == node:
                    break
            if len(component) > 1:
                found.append(sorted(component))

    for node in sorted(successors):
        if node not in index:
            visit(node)
    return sorted(found)


def deferred(
    found: Iterable[Import],
    package: str = PACKAGE,
    optional: frozenset[str] = OPTIONAL_EXTRAS,
    deferring: Mapping[str, frozenset[str] | None] = DEFERRING,
) -> list[str]:
    """Every import inside a function that is not allowed there.

    Allowed: an optional extra anywhere; a neurotrack module inside the functions ``deferring``
    names for the importing module. The layer check still applies to the latter.
    """
    bad = []
    for imp in found:
        if imp.function is None or imp.target.partition(".")[0] in optional:
            continue
        internal = imp.target == package or imp.target.startswith(f"{package}.")
        if internal and imp.importer in deferring:
            allowed = deferring[imp.importer]
            if allowed is None or imp.function.partition(".")[0] in allowed:
                continue
        bad.append(f"{imp.where()} imports {imp.target} inside a function")
    return bad


def _lines(items: Iterable[object]) -> str:
    return "\n".join(str(item) for item in items)


# ------------------------------------------------------------------------ the real tree


def test_every_module_has_a_layer():
    missing = unplaced(modules(SRC), LAYERS)
    assert not missing, "place these modules in tests/test_layers.py LAYERS:\n" + _lines(missing)


def test_every_layer_entry_places_a_module():
    unused = stale(modules(SRC), LAYERS)
    assert not unused, "entries of LAYERS that match no module:\n" + _lines(unused)


def test_the_target_layout_is_placed():
    assert not unplaced(EXPECTED_MODULES, LAYERS)
    assert sorted(set(LAYERS.values())) == list(range(9))


def test_imports_point_down():
    bad = violations(edges(SRC), LAYERS)
    assert not bad, "upward imports:\n" + _lines(bad)


def test_no_import_cycle():
    found = cycles(edges(SRC))
    assert not found, "import cycles:\n" + _lines(" <-> ".join(c) for c in found)


def test_no_import_inside_a_function():
    bad = deferred(imports(SRC))
    assert not bad, (
        "imports inside functions (only optional extras may be: "
        f"{', '.join(sorted(OPTIONAL_EXTRAS))}):\n" + _lines(bad)
    )


# ------------------------------------------------- the checker on a deliberately bad tree


def _tree(root: Path, files: Mapping[str, tuple[str, ...]]) -> Path:
    for relative, lines in files.items():
        path = root / "neurotrack" / relative
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text("".join(f"{line}\n" for line in lines), encoding="utf-8")
    return root


# The back-edges measured on main before issue 10, each placed where its modules now live.
BAD: dict[str, tuple[str, ...]] = {
    "__init__.py": ("from neurotrack.compare import compare",),
    "layout.py": ("COLUMNS = ()",),
    "metrics.py": ("from neurotrack.result import COLUMNS",),
    "result.py": (
        "from .metrics import compute_metrics",
        "class Result:",
        "    def write_run_files(self):",
        "        from neurotrack.plots import save_figures",
    ),
    "batch.py": ("import threading",),
    "compare.py": ("from neurotrack import batch",),
    "experiments/__init__.py": (),
    "experiments/sweep.py": (
        "from neurotrack.plots.sweep import save_sweep_figures",
        "def run_pieces():",
        "    from neurotrack.batch import simulate_batch",
        "    from dask.distributed import Client",
    ),
    "plots/__init__.py": ("from .sweep import save_sweep_figures",),
    "plots/sweep.py": (
        "from ..experiments.sweep import HISTOGRAM_METRICS",
        "from neurotrack import layout",
    ),
    "plots/run.py": (
        "import neurotrack.result",
        "import neurotrack",
    ),
    "sweep.py": (),
    "cli.py": (
        "def run():",
        "    from neurotrack.simulate import simulate",
        "    import json",
    ),
}


def test_edges_resolve_absolute_relative_and_from_imports(tmp_path):
    graph = {(e.importer, e.target, e.function) for e in edges(_tree(tmp_path, BAD))}
    assert ("neurotrack.metrics", "neurotrack.result", None) in graph
    assert ("neurotrack.result", "neurotrack.metrics", None) in graph  # from .metrics
    assert ("neurotrack.result", "neurotrack.plots", "Result.write_run_files") in graph
    assert ("neurotrack.compare", "neurotrack.batch", None) in graph  # from neurotrack import
    assert ("neurotrack.plots", "neurotrack.plots.sweep", None) in graph  # from .sweep
    assert ("neurotrack.plots.sweep", "neurotrack.experiments.sweep", None) in graph  # from ..
    assert ("neurotrack.plots.sweep", "neurotrack.layout", None) in graph
    assert ("neurotrack.plots.run", "neurotrack.result", None) in graph
    assert ("neurotrack.plots.run", "neurotrack", None) in graph
    assert not any(e.target.startswith("dask") for e in edges(tmp_path))


def test_upward_imports_are_reported(tmp_path):
    bad = violations(edges(_tree(tmp_path, BAD)), LAYERS)
    reported = {line.split(" at ")[0] for line in bad}
    assert reported == {
        "neurotrack.metrics (layer 1) imports neurotrack.result (layer 4)",
        "neurotrack.result (layer 4) imports neurotrack.plots (layer 6)",
        "neurotrack.experiments.sweep (layer 5) imports neurotrack.plots.sweep (layer 6)",
        "neurotrack.plots.run (layer 6) imports neurotrack (layer 8)",
    }
    assert "at neurotrack.result:4 in Result.write_run_files()" in _lines(bad)


def test_modules_without_a_layer_are_reported(tmp_path):
    assert unplaced(modules(_tree(tmp_path, BAD)), LAYERS) == ["neurotrack.sweep"]
    graph = [Import("neurotrack.plots.sweep", "neurotrack.sweep", 1)]
    assert violations(graph, LAYERS) == [
        "neurotrack.plots.sweep (layer 6) imports neurotrack.sweep (no layer) "
        "at neurotrack.plots.sweep:1"
    ]
    assert stale(["neurotrack.params", "neurotrack.plots.run"], LAYERS) == sorted(
        set(LAYERS) - {"neurotrack.params", "neurotrack.plots.*"}
    )


def test_cycles_are_reported(tmp_path):
    assert cycles(edges(_tree(tmp_path, BAD))) == [
        ["neurotrack.experiments.sweep", "neurotrack.plots.sweep"],
        ["neurotrack.metrics", "neurotrack.result"],
    ]


def test_cycles_use_module_level_imports_only():
    graph = [
        Import("neurotrack.sweep", "neurotrack.plots", 1),
        Import("neurotrack.plots", "neurotrack.sweep", 9, "histograms"),
        Import("neurotrack.batch", "neurotrack.batch", 1),
    ]
    assert cycles(graph) == []
    assert cycles([*graph, Import("neurotrack.plots", "neurotrack.sweep", 1)]) == [
        ["neurotrack.plots", "neurotrack.sweep"]
    ]


def test_imports_inside_functions_are_reported(tmp_path):
    bad = deferred(imports(_tree(tmp_path, BAD)))
    assert bad == [
        "neurotrack.cli:3 in run() imports json inside a function",
        "neurotrack.experiments.sweep:3 in run_pieces() imports neurotrack.batch inside a function",
        "neurotrack.result:4 in Result.write_run_files() imports neurotrack.plots inside a "
        "function",
    ]


def test_the_package_root_may_defer_in_getattr_only():
    lazy = Import("neurotrack", "neurotrack.simulate", 40, "__getattr__")
    eager = Import("neurotrack", "neurotrack.simulate", 50, "helper")
    assert deferred([lazy]) == []
    assert deferred([eager]) == [
        "neurotrack:50 in helper() imports neurotrack.simulate inside a function"
    ]
