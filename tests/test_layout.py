"""How the package reads: short solver functions, JAX's public API only, and its exports."""

import ast
import pathlib

import jaxsens as js

PACKAGE = pathlib.Path(js.__file__).parent
SOLVER_MODULES = (
    "_pronto",
    "_descent",
    "_newton",
    "_bfgs",
    "_continuous_descent",
    "_search",
    "_regulator",
    "_riccati",
    "_linearize",
    "_projection",
    "_adjoint",
    "_diagnostics",
    "_solution",
)
# The one module that reads JAX's internals: its jaxpr transform needs a primitive that JAX does
# not export (each such import says why).
PRIVATE_JAX_ALLOWED = ("_scalarize.py",)


def _functions(path):
    tree = ast.parse(path.read_text())
    return [node for node in ast.walk(tree) if isinstance(node, ast.FunctionDef | ast.AsyncFunctionDef)]


def test_no_solver_function_is_longer_than_80_lines():
    lengths = {
        f"{module}.{fn.name}": fn.end_lineno - fn.lineno + 1
        for module in SOLVER_MODULES
        for fn in _functions(PACKAGE / f"{module}.py")
    }
    assert max(lengths.values()) <= 80, sorted(lengths.items(), key=lambda kv: -kv[1])[:3]


def test_no_private_jax_imports_outside_the_scalarize_transform():
    found = []
    for path in PACKAGE.rglob("*.py"):
        if path.name in PRIVATE_JAX_ALLOWED:
            continue
        for node in ast.walk(ast.parse(path.read_text())):
            names = [node.module or ""] if isinstance(node, ast.ImportFrom) else []
            names += [alias.name for alias in node.names] if isinstance(node, ast.Import) else []
            found += [f"{path.name}: {name}" for name in names if "._src" in name or name.startswith("jax._src")]
    assert not found, found


def test_every_strategy_is_exported_flat():
    """The strategies a user composes, and the types a strategy of their own deals in, are
    top-level names, each a subclass of its abstract base."""
    for name in ("FirstOrder", "Newton", "BFGS", "ContinuousFirstOrder"):
        assert issubclass(getattr(js, name), js.AbstractDescent), name
    assert issubclass(js.Armijo, js.AbstractSearch)
    for name in ("Iterate", "Direction", "SearchResult", "Regulator"):
        assert hasattr(js, name), name
