"""The package's layering, read from the source with `ast` (nothing here imports jaxengine).

Every `import` and `from ... import` in jaxengine/ and optim/ counts, at module level and
inside functions alike (a function-level import is still a dependency, only a later one);
relative imports are resolved against the importing module's package. The rules:

- design imports nothing above design (design/presets.py and design/toml.py may import
  physics.gas inside a function, for the heat-release calibration of a loaded engine);
- physics imports only physics and design: not numerics, not the top level, not the edges;
- numerics imports neither the edges (cli, plotting, cache, devices) nor simulate or result
  (nor the package's __init__, which imports both);
- jaxengine never imports optim;
- optim uses only jaxengine's public names: `import jaxengine as je` with `je.X` for X in
  `jaxengine.__all__`, `from jaxengine import X` for X in `__all__`, and from `jaxengine.cli`
  the names without a leading underscore (its plugin interface);
- no import circle among the modules of jaxengine/ and optim/;
- no function or method longer than `MAX_FUNCTION_LINES` lines, except those listed in
  `LONG_FUNCTIONS` with the reason.

Each failure names the file, the line and the rule.
"""

from __future__ import annotations

import ast
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = ("jaxengine", "optim")
MAX_FUNCTION_LINES = 80
EDGES = ("cli", "plotting", "cache", "devices")

# (file relative to the repository, qualified function name) -> why it stays longer.
LONG_FUNCTIONS: dict[tuple[str, str], str] = {}

# design modules that may import physics.gas inside a function (heat-release calibration).
LAZY_GAS = ("jaxengine.design.presets", "jaxengine.design.toml")


@dataclass(frozen=True)
class Import:
    """One imported module (the nearest module of the tree for `from m import name`)."""

    source: str  # importing module, dotted
    path: str  # its file, relative to the repository
    line: int
    target: str  # imported module, dotted, absolute
    names: tuple[str, ...]  # for `from target import a, b`: ("a", "b"); else ()
    lazy: bool  # inside a function


def _module_name(path: Path) -> str:
    parts = list(path.relative_to(ROOT).with_suffix("").parts)
    if parts[-1] == "__init__":
        parts.pop()
    return ".".join(parts)


def _sources(root: Path = ROOT) -> dict[str, Path]:
    files = (p for package in PACKAGES for p in sorted((root / package).rglob("*.py")))
    return {_module_name(p): p for p in files if "__pycache__" not in p.parts}


MODULES = _sources()


def _package_of(module: str, path: Path) -> str:
    return module if path.name == "__init__.py" else module.rpartition(".")[0]


def _resolve(node: ast.ImportFrom, module: str, path: Path) -> str:
    if node.level == 0:
        return node.module or ""
    base = _package_of(module, path).split(".")
    base = base[: len(base) - (node.level - 1)]
    return ".".join(base + ([node.module] if node.module else []))


def _nearest_module(name: str) -> str:
    """The longest prefix of `name` that is a module of the tree (`name` if none is)."""
    parts = name.split(".")
    for end in range(len(parts), 0, -1):
        if ".".join(parts[:end]) in MODULES:
            return ".".join(parts[:end])
    return name


class _Collector(ast.NodeVisitor):
    def __init__(self, module: str, path: Path):
        self.module, self.path, self.depth, self.found = module, path, 0, []
        self.rel = str(path.relative_to(ROOT))

    def _add(self, line: int, target: str, names: tuple[str, ...] = ()):
        self.found.append(Import(self.module, self.rel, line, target, names, self.depth > 0))

    def visit_FunctionDef(self, node):
        self.depth += 1
        self.generic_visit(node)
        self.depth -= 1

    visit_AsyncFunctionDef = visit_FunctionDef
    visit_Lambda = visit_FunctionDef

    def visit_Import(self, node: ast.Import):
        for alias in node.names:
            self._add(node.lineno, _nearest_module(alias.name))

    def visit_ImportFrom(self, node: ast.ImportFrom):
        base = _resolve(node, self.module, self.path)
        for alias in node.names:
            sub = f"{base}.{alias.name}"
            if sub in MODULES:  # `from package import submodule`
                self._add(node.lineno, sub)
            else:
                self._add(node.lineno, _nearest_module(base), (alias.name,))


def _tree(path: Path) -> ast.Module:
    return ast.parse(path.read_text(), filename=str(path))


def imports_of(module: str, path: Path) -> list[Import]:
    collector = _Collector(module, path)
    collector.visit(_tree(path))
    return collector.found


ALL_IMPORTS = [imp for module, path in MODULES.items() for imp in imports_of(module, path)]


def _inside(module: str, package: str) -> bool:
    return module == package or module.startswith(package + ".")


def _layer_rule(imp: Import) -> str | None:
    """The import rule `imp` breaks, or None."""
    src, dst = imp.source, imp.target
    if _inside(src, "jaxengine") and _inside(dst, "optim"):
        return "jaxengine never imports optim"
    if not _inside(dst, "jaxengine"):
        return None
    if _inside(src, "jaxengine.design"):
        if _inside(dst, "jaxengine.design"):
            return None
        if dst == "jaxengine.physics.gas" and src in LAZY_GAS and imp.lazy:
            return None
        return "design imports nothing above design (presets/toml: physics.gas, lazily)"
    if _inside(src, "jaxengine.physics"):
        if _inside(dst, "jaxengine.physics") or _inside(dst, "jaxengine.design"):
            return None
        return "physics imports only physics and design"
    if _inside(src, "jaxengine.numerics"):
        above = [f"jaxengine.{m}" for m in (*EDGES, "simulate", "result")]
        if dst == "jaxengine" or any(_inside(dst, m) for m in above):
            return "numerics imports neither the edges nor simulate/result/jaxengine"
    return None


def _format(imp: Import, rule: str) -> str:
    return f"{imp.path}:{imp.line}: imports {imp.target}: {rule}"


def layer_violations(imports: list[Import]) -> list[str]:
    return [_format(imp, rule) for imp in imports if (rule := _layer_rule(imp))]


def test_layers():
    bad = layer_violations(ALL_IMPORTS)
    assert not bad, "\n".join(bad)


def find_cycle(imports: list[Import]) -> list[Import] | None:
    """One import circle among the tree's modules, as the imports that close it."""
    graph: dict[str, list[Import]] = {m: [] for m in MODULES}
    for imp in imports:
        if imp.target in MODULES and imp.target != imp.source:
            graph[imp.source].append(imp)
    state: dict[str, int] = {}  # 1: on the current path, 2: done
    path: list[Import] = []

    def visit(module: str) -> list[Import] | None:
        state[module] = 1
        for imp in graph[module]:
            if state.get(imp.target) == 1:  # back to a module on the path: a circle
                start = next(i for i, p in enumerate(path) if p.source == imp.target)
                return [*path[start:], imp]
            if imp.target not in state:
                path.append(imp)
                if found := visit(imp.target):
                    return found
                path.pop()
        state[module] = 2
        return None

    for module in sorted(graph):
        if module not in state and (found := visit(module)):
            return found
    return None


def _format_cycle(cycle: list[Import]) -> str:
    steps = "\n".join(f"  {imp.path}:{imp.line}: {imp.source} -> {imp.target}" for imp in cycle)
    return f"import circle {' -> '.join([cycle[0].source, *(i.target for i in cycle)])}:\n{steps}"


def test_no_import_circle():
    cycle = find_cycle(ALL_IMPORTS)
    assert cycle is None, _format_cycle(cycle)


def public_names(init: Path = ROOT / "jaxengine" / "__init__.py") -> set[str]:
    """`jaxengine.__all__`, read from the AST of jaxengine/__init__.py."""
    for node in _tree(init).body:
        if isinstance(node, ast.Assign) and any(
            isinstance(t, ast.Name) and t.id == "__all__" for t in node.targets
        ):
            return set(ast.literal_eval(node.value))
    raise AssertionError(f"{init}: no __all__")


def _jaxengine_aliases(tree: ast.AST) -> set[str]:
    """Names bound to the jaxengine package by `import jaxengine [as je]`."""
    return {
        alias.asname or alias.name
        for node in ast.walk(tree)
        if isinstance(node, ast.Import)
        for alias in node.names
        if alias.name == "jaxengine"
    }


def _private_attribute_uses(rel: str, tree: ast.AST, public: set[str]) -> Iterator[str]:
    aliases = _jaxengine_aliases(tree)
    for node in ast.walk(tree):
        if (
            isinstance(node, ast.Attribute)
            and isinstance(node.value, ast.Name)
            and node.value.id in aliases
            and node.attr not in public
        ):
            yield f"{rel}:{node.lineno}: {node.value.id}.{node.attr}: not in jaxengine.__all__"


def _private_import(imp: Import, public: set[str]) -> str | None:
    if imp.target == "jaxengine":
        hidden = [n for n in imp.names if n not in public]
        return f"{', '.join(hidden)} not in jaxengine.__all__" if hidden else None
    if imp.target == "jaxengine.cli":
        if not imp.names:
            return "import the names of jaxengine.cli, not the module"
        hidden = [n for n in imp.names if n.startswith("_")]
        return f"{', '.join(hidden)}: private to jaxengine.cli" if hidden else None
    if _inside(imp.target, "jaxengine"):
        return "jaxengine's modules are not public: use the names in jaxengine.__all__"
    return None


def optim_private_uses(imports: list[Import], public: set[str]) -> list[str]:
    bad = [
        f"{imp.path}:{imp.line}: imports {imp.target}: {why}"
        for imp in imports
        if _inside(imp.source, "optim") and (why := _private_import(imp, public))
    ]
    for module, path in MODULES.items():
        if _inside(module, "optim"):
            bad += _private_attribute_uses(str(path.relative_to(ROOT)), _tree(path), public)
    return bad


def test_optim_uses_only_public_names():
    bad = optim_private_uses(ALL_IMPORTS, public_names())
    assert not bad, "optim uses only jaxengine's public names:\n" + "\n".join(bad)


def _functions(tree: ast.AST, prefix: str = "") -> Iterator[tuple[str, ast.AST]]:
    for node in ast.iter_child_nodes(tree):
        if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)):
            yield prefix + node.name, node
            yield from _functions(node, f"{prefix}{node.name}.")
        elif isinstance(node, ast.ClassDef):
            yield from _functions(node, f"{prefix}{node.name}.")
        else:
            yield from _functions(node, prefix)


def _long_in(rel: str, tree: ast.AST) -> list[str]:
    bad = []
    for name, node in _functions(tree):
        lines = node.end_lineno - node.lineno + 1
        if lines > MAX_FUNCTION_LINES and (rel, name) not in LONG_FUNCTIONS:
            bad.append(f"{rel}:{node.lineno}: {name} is {lines} lines")
    return bad


def long_functions(modules: dict[str, Path] = MODULES) -> list[str]:
    """Functions over `MAX_FUNCTION_LINES` lines (the `def` line to the last, decorators
    excluded) that `LONG_FUNCTIONS` does not list."""
    return [bad for p in modules.values() for bad in _long_in(str(p.relative_to(ROOT)), _tree(p))]


def test_no_long_functions():
    bad = long_functions()
    assert not bad, f"functions over {MAX_FUNCTION_LINES} lines:\n" + "\n".join(bad)


def test_long_function_exceptions_exist():
    # A listed exception that has been shortened or removed is dropped from the list.
    present = {
        (str(p.relative_to(ROOT)), name): node.end_lineno - node.lineno + 1
        for p in MODULES.values()
        for name, node in _functions(_tree(p))
    }
    stale = [k for k in LONG_FUNCTIONS if present.get(k, 0) <= MAX_FUNCTION_LINES]
    assert not stale, f"LONG_FUNCTIONS lists functions that are short or gone: {stale}"


# The checks themselves: each rule fails on a source that breaks it.


def _imports_of_source(module: str, source: str) -> list[Import]:
    rel = Path(*module.split(".")).with_suffix(".py")
    collector = _Collector(module, ROOT / rel)
    collector.visit(ast.parse(source))
    return collector.found


@pytest.mark.parametrize(
    "module, source, rule",
    [
        ("jaxengine.physics.gas", "from ..numerics import cycle", "physics imports only"),
        ("jaxengine.physics.gas", "def f():\n    import jaxengine.cli", "physics imports only"),
        ("jaxengine.physics.tribology.ring", "from ... import simulate", "physics imports only"),
        ("jaxengine.numerics.cycle", "from ..result import Result", "numerics imports neither"),
        ("jaxengine.numerics.cycle", "def f():\n    from .. import devices", "numerics"),
        ("jaxengine.design.units", "from ..physics import gas", "design imports nothing"),
        ("jaxengine.design.presets", "from ..physics import gas", "design imports nothing"),
        ("jaxengine.design.params", "def f():\n    from ..physics import gas", "design"),
        ("jaxengine.simulate", "def f():\n    import optim.sweep", "never imports optim"),
    ],
)
def test_a_broken_layer_rule_is_named(module, source, rule):
    bad = layer_violations(_imports_of_source(module, source))
    assert len(bad) == 1 and rule in bad[0], bad


def test_a_lazy_gas_import_in_presets_is_allowed():
    source = "def f():\n    from ..physics.gas import calibrate_heat_release"
    assert not layer_violations(_imports_of_source("jaxengine.design.presets", source))


def test_an_import_circle_is_named():
    extra = _imports_of_source("jaxengine.design.units", "def f():\n    from . import presets")
    cycle = find_cycle(ALL_IMPORTS + extra)
    assert cycle is not None
    message = _format_cycle(cycle)
    assert "jaxengine.design.units -> jaxengine.design.presets" in message, message
    assert "jaxengine/design/units.py:2" in message, message


@pytest.mark.parametrize(
    "source, hidden",
    [
        ("from jaxengine.design.toml import ConfigError", "not public"),
        ("from jaxengine import _PARAM_PATHS", "_PARAM_PATHS not in"),
        ("from jaxengine.cli import UsageError, _engine", "_engine: private"),
        ("import jaxengine.design.params", "not public"),
    ],
)
def test_a_private_import_in_optim_is_named(source, hidden):
    imports = _imports_of_source("optim.sweep", source)
    bad = [why for imp in imports if (why := _private_import(imp, public_names()))]
    assert len(bad) == 1 and hidden in bad[0], bad


def test_a_private_attribute_in_optim_is_named():
    tree = ast.parse("import jaxengine as je\nje.simulate\nje.design.toml.design_key")
    bad = list(_private_attribute_uses("optim/x.py", tree, public_names()))
    assert bad == ["optim/x.py:3: je.design: not in jaxengine.__all__"], bad


def test_a_long_function_is_named():
    # A method of exactly MAX_FUNCTION_LINES lines (def line included, decorator not) passes;
    # one line more is named with its class.
    body = "\n".join(f"        x{i} = {i}" for i in range(MAX_FUNCTION_LINES - 1))
    source = f"class C:\n    @decorator\n    def long(self):\n{body}\n"
    assert _long_in("optim/x.py", ast.parse(source)) == []
    longer = source + "        y = 0\n"
    bad = _long_in("optim/x.py", ast.parse(longer))
    assert bad == [f"optim/x.py:3: C.long is {MAX_FUNCTION_LINES + 1} lines"], bad
