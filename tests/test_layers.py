"""The package's layering: no import cycle anywhere in vipopt/ (function-level imports included),
the study kinds never import their registry, and every kind module has the kind interface."""

import ast
from pathlib import Path

import pytest

import vipopt.studies as studies

PACKAGE = Path(__file__).resolve().parents[1] / "vipopt"


def _module_name(path):
    rel = path.relative_to(PACKAGE.parent).with_suffix("")
    parts = list(rel.parts)
    if parts[-1] == "__init__":
        parts = parts[:-1]
    return ".".join(parts)


def _imports(path):
    """Every vipopt module that a file imports, at any depth of the file (functions included)."""
    name = _module_name(path)
    package = name if path.name == "__init__.py" else name.rsplit(".", 1)[0]
    out = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.Import):
            out |= {a.name for a in node.names if a.name.startswith("vipopt")}
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.split(".")
                base = base[: len(base) - node.level + 1]
                mod = ".".join(base + ([node.module] if node.module else []))
            else:
                mod = node.module or ""
            if not mod.startswith("vipopt"):
                continue
            out.add(mod)
            for a in node.names:  # "from . import sweep" imports a module
                if (PACKAGE.parent / (mod.replace(".", "/") + f"/{a.name}.py")).exists():
                    out.add(f"{mod}.{a.name}")
    return out


def _graph():
    files = {_module_name(p): p for p in PACKAGE.rglob("*.py")}
    graph = {}
    for name, path in files.items():
        deps = set()
        for mod in _imports(path):
            # importing a.b.c also runs a/__init__ and a/b/__init__; the package faces are not
            # counted (vipopt/__init__ re-exports the public API), the module itself is
            if mod in files and mod != name:
                deps.add(mod)
        graph[name] = deps - {"vipopt"}
    return graph


def _find_cycle(graph):
    state, stack = {}, []

    def visit(n):
        state[n] = 1
        stack.append(n)
        for m in graph.get(n, ()):
            if state.get(m) == 1:
                return stack[stack.index(m):] + [m]
            if m not in state:
                found = visit(m)
                if found:
                    return found
        stack.pop()
        state[n] = 2
        return None

    for n in graph:
        if n not in state:
            found = visit(n)
            if found:
                return found
    return None


def test_no_import_cycle_in_the_package():
    graph = _graph()
    assert len(graph) > 20  # the walk found the package
    assert _find_cycle(graph) is None, " -> ".join(_find_cycle(graph))


def test_the_cycle_finder_finds_a_cycle():
    assert _find_cycle({"a": {"b"}, "b": {"c"}, "c": {"a"}}) == ["a", "b", "c", "a"]
    assert _find_cycle({"a": {"b"}, "b": set()}) is None


def test_no_kind_imports_the_registry_and_the_model_never_imports_the_studies():
    graph = _graph()
    for name, deps in graph.items():
        # the registry's readers: study files, the option reference, the starter files
        if name.startswith("vipopt.studies.") and name not in ("vipopt.studies.spec", "vipopt.studies.reference",
                                                               "vipopt.studies.starter"):
            assert "vipopt.studies" not in deps, name
        if not name.startswith("vipopt.studies") and name not in ("vipopt", "vipopt.cli", "vipopt.__main__"):
            assert not any(d.startswith("vipopt.studies") for d in deps), name


@pytest.mark.parametrize("name", sorted(studies.KINDS))
def test_every_kind_module_is_named_after_its_kind_and_has_the_interface(name):
    import importlib

    module = importlib.import_module(f"vipopt.studies.{name}")
    assert module.NAME == name and isinstance(module.HELP, str) and module.HELP
    assert callable(module.run)
    kind = studies.KINDS[name]
    assert kind.run is module.run and kind.options == tuple(module.OPTIONS)
    assert len({o.name for o in kind.options}) == len(kind.options)
