"""The package's layers, read from the source with ``ast`` (nothing is imported): no import
cycle, and no module imports one of a higher layer, counting imports inside functions too."""

from __future__ import annotations

import ast
import pathlib

import pytest

ROOT = pathlib.Path(__file__).resolve().parents[1] / "jaxlc"

# Layer of each module, by its longest matching name prefix; lower layers never import higher ones.
LAYERS = {
    "jaxlc.sim": 0,
    "jaxlc.actions": 0,
    "jaxlc.files": 0,
    "jaxlc.errors": 0,
    "jaxlc.framestack": 0,
    "jaxlc.spaces": 0,
    "jaxlc.compile_cache": 0,
    "jaxlc.plotting": 0,
    "jaxlc": 1,
    "jaxlc.env": 1,
    "jaxlc.render": 1,  # the package itself exports the env
    "jaxlc.agent": 2,
    "jaxlc.replay": 2,
    "jaxlc.demos": 2,
    "jaxlc.interop": 2,
    "jaxlc.evaluation": 3,
    "jaxlc.core": 3,  # the compiled training step: below the config, so it never sees one
    "jaxlc.viz": 3,
    "jaxlc.config": 4,
    "jaxlc.harness": 5,
    "jaxlc.analysis": 6,
    "jaxlc.cli": 7,
    "jaxlc.__main__": 7,
    "jaxlc.train": 7,
}
LAYER_NAMES = ["base", "env", "agent/replay/demos", "evaluation/core", "config", "harness", "analysis", "cli"]

# The package's public attributes that live higher up, imported by its ``__getattr__`` on
# first use (PEP 562): not a dependency of ``import jaxlc``, so no layer, cycle or lazy check.
FACADE = {("jaxlc", "jaxlc.harness.policy_file"): "load_policy"}

# Where a jaxlc import may sit inside a function, and why.
LAZY_ALLOWED = {
    "jaxlc.cli": "each command imports what it runs, so `jaxlc --help` and usage errors stay fast",
}


def _module_name(path: pathlib.Path) -> str:
    parts = list(path.relative_to(ROOT.parent).with_suffix("").parts)
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def _modules() -> dict[str, pathlib.Path]:
    return {_module_name(p): p for p in sorted(ROOT.rglob("*.py"))}


MODULES = _modules()


def _resolve(module: str, name: str | None) -> str:
    """``from module import name``: the submodule where it is one, else the module."""
    full = f"{module}.{name}" if name else module
    return full if full in MODULES else module


def _imports(name: str, path: pathlib.Path) -> list[tuple[str, int, bool]]:
    """(imported jaxlc module, line, inside a function) for every import in the file."""
    found = []
    package = name if path.name == "__init__.py" else name.rpartition(".")[0]

    def visit(node, in_function):
        for child in ast.iter_child_nodes(node):
            inner = in_function or isinstance(child, (ast.FunctionDef, ast.AsyncFunctionDef, ast.Lambda))
            if isinstance(child, ast.Import):
                found.extend(
                    (a.name, child.lineno, in_function) for a in child.names if a.name.split(".")[0] == "jaxlc"
                )
            elif isinstance(child, ast.ImportFrom):
                module = child.module or ""
                if child.level:  # relative: from the file's package
                    base = package.split(".")[: len(package.split(".")) - child.level + 1]
                    module = ".".join(base + ([module] if module else []))
                if module.split(".")[0] == "jaxlc":
                    found.extend((_resolve(module, a.name), child.lineno, in_function) for a in child.names)
            visit(child, inner)

    visit(ast.parse(path.read_text(), str(path)), False)
    return found


GRAPH = {name: [i for i in _imports(name, path) if (name, i[0]) not in FACADE] for name, path in MODULES.items()}


def _layer(module: str) -> int:
    parts = module.split(".")
    for i in range(len(parts), 0, -1):
        prefix = ".".join(parts[:i])
        if prefix in LAYERS:
            return LAYERS[prefix]
    raise KeyError(module)


def _where(module: str, line: int) -> str:
    return f"{MODULES[module].relative_to(ROOT.parent)}:{line}"


def test_the_graph_is_read():
    """The parser sees the imports it should (a guard against a test that checks nothing)."""
    assert len(MODULES) > 40 and "jaxlc.harness.experiment" in MODULES
    assert ("jaxlc.harness.trained", False) in {(m, lazy) for m, _, lazy in GRAPH["jaxlc.harness.results"]}
    assert any(lazy for _, _, lazy in GRAPH["jaxlc.cli.train"])


def test_the_facade_is_only_lazy_attributes():
    """Each FACADE import sits in the package's module ``__getattr__`` and nowhere else."""
    for (module, target), attribute in FACADE.items():
        tree = ast.parse(MODULES[module].read_text())
        getattr_fn = next(n for n in tree.body if isinstance(n, ast.FunctionDef) and n.name == "__getattr__")
        count = lambda node, t=target: sum(isinstance(a, ast.ImportFrom) and a.module == t for a in ast.walk(node))
        assert count(getattr_fn) >= 1 and count(tree) == count(getattr_fn), (module, target)
        assert getattr(__import__(module), attribute).__module__ == target


def test_every_module_has_a_layer():
    missing = [m for m in MODULES if not any(m == p or m.startswith(p + ".") for p in LAYERS)]
    assert not missing, f"modules without a layer in tests/test_layers.py's LAYERS: {missing}"


def test_no_module_imports_a_higher_layer():
    bad = []
    for module, imports in GRAPH.items():
        for target, line, _ in imports:
            if _layer(target) > _layer(module):
                bad.append(
                    f"{_where(module, line)}: {module} ({LAYER_NAMES[_layer(module)]}) imports {target} "
                    f"({LAYER_NAMES[_layer(target)]}, a higher layer)"
                )
    assert not bad, "\n".join(bad)


def test_no_import_cycle():
    """Depth-first search over every import (top-level and inside functions) of jaxlc modules."""
    edges = {m: sorted({(t, line) for t, line, _ in imports if t != m}) for m, imports in GRAPH.items()}
    state, stack = {}, []  # state: 1 on the current path, 2 done

    def visit(module):
        state[module] = 1
        for target, line in edges.get(module, []):
            stack.append((module, line, target))
            if state.get(target) == 1:
                cycle = stack[[s[0] for s in stack].index(target) :]
                pytest.fail("import cycle: " + " -> ".join(f"{m} ({_where(m, ln)}) imports {t}" for m, ln, t in cycle))
            if state.get(target) is None and target in MODULES:
                visit(target)
            stack.pop()
        state[module] = 2

    for module in MODULES:
        if module not in state:
            visit(module)


def test_imports_inside_functions_only_where_allowed():
    """A jaxlc import inside a function hides a dependency (or dodges a cycle): only LAZY_ALLOWED's."""
    bad = [
        f"{_where(m, line)}: {m} imports {t} inside a function"
        for m, imports in GRAPH.items()
        for t, line, lazy in imports
        if lazy and not any(m == p or m.startswith(p + ".") for p in LAZY_ALLOWED)
    ]
    assert not bad, "\n".join(bad)


def _reachable(module: str) -> set[str]:
    seen, todo = set(), [module]
    while todo:
        for target, _, _ in GRAPH.get(todo.pop(), []):
            if target not in seen:
                seen.add(target)
                todo.append(target)
    return seen


def test_the_compiled_core_never_sees_the_config():
    """jaxlc.core reaches neither the run's Config nor the harness through any chain of imports,
    and no parameter or return annotation of its functions names ``Config``."""
    core = [m for m in MODULES if m.startswith("jaxlc.core.")]
    assert {"jaxlc.core.train_d3qn", "jaxlc.core.train_bc"} <= set(core)
    for module in core:
        bad = sorted(t for t in _reachable(module) if t == "jaxlc.config" or t.startswith("jaxlc.harness"))
        assert not bad, f"{module} reaches {bad}"
        for node in ast.walk(ast.parse(MODULES[module].read_text())):
            if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)):
                args = node.args.posonlyargs + node.args.args + node.args.kwonlyargs
                notes = [a.annotation for a in args if a.annotation is not None] + [node.returns]
                names = {n.id for note in notes if note is not None for n in ast.walk(note) if isinstance(n, ast.Name)}
                assert "Config" not in names, f"{module}.{node.name} takes or returns a Config"


def test_only_the_harness_builds_environments_from_a_config():
    """``cfg.make_env()`` is called in jaxlc.harness (and the config that defines it) only."""
    calls = [
        f"{_where(m, node.lineno)}"
        for m, path in MODULES.items()
        if not m.startswith(("jaxlc.harness", "jaxlc.config"))
        for node in ast.walk(ast.parse(path.read_text()))
        if isinstance(node, ast.Call) and isinstance(node.func, ast.Attribute) and node.func.attr == "make_env"
    ]
    assert not calls, "make_env() outside the harness: " + ", ".join(calls)
