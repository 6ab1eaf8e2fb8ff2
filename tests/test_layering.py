"""The package's import graph has no circle: every `gdqn_jax` import in every module, lazy ones
inside functions included (a lazy import is how a circle hides), read from the source. The
package root, which only re-exports (and which a module may import for its version), is left
out."""

from __future__ import annotations

import ast
from pathlib import Path

import gdqn_jax

ROOT = Path(gdqn_jax.__file__).parent
# The old module name is an alias of the new one (it imports nothing else).
ALIASES = {"gdqn_jax.io"}


def _modules() -> dict[str, Path]:
    out = {}
    for path in ROOT.rglob("*.py"):
        parts = path.relative_to(ROOT.parent).with_suffix("").parts
        name = ".".join(parts[:-1] if parts[-1] == "__init__" else parts)
        out[name] = path
    return out


def _imports(name: str, path: Path, modules: dict[str, Path]) -> set[str]:
    package = name if path.name == "__init__.py" else name.rpartition(".")[0]
    found = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.Import):
            found |= {a.name for a in node.names}
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:
                base = ".".join(package.split(".")[: len(package.split(".")) - node.level + 1]
                                + ([base] if base else []))
            for alias in node.names:  # `from pkg import submodule` depends on the submodule
                sub = f"{base}.{alias.name}"
                found.add(sub if sub in modules else base)
    return {m for m in found if m in modules and m != name and m != "gdqn_jax"}


def graph() -> dict[str, set[str]]:
    modules = _modules()
    return {n: _imports(n, p, modules) for n, p in modules.items() if n not in ALIASES}


def find_cycle(edges: dict[str, set[str]]) -> list[str] | None:
    state: dict[str, int] = {}  # 1: on the current path, 2: done
    path: list[str] = []

    def visit(n):
        state[n] = 1
        path.append(n)
        for m in sorted(edges.get(n, ())):
            if state.get(m) == 1:
                return path[path.index(m):] + [m]
            if m not in state and (c := visit(m)):
                return c
        state[n] = 2
        path.pop()
        return None

    for n in sorted(edges):
        if n not in state and (c := visit(n)):
            return c
    return None


def test_the_cycle_finder_finds_a_circle():
    assert find_cycle({"a": {"b"}, "b": {"c"}, "c": {"a"}}) == ["a", "b", "c", "a"]
    assert find_cycle({"a": {"b"}, "b": {"c"}, "c": set()}) is None


def test_the_package_has_no_import_circle():
    edges = graph()
    assert "gdqn_jax.env.state" in edges["gdqn_jax.env.strike"]  # the graph is read
    cycle = find_cycle(edges)
    assert cycle is None, " -> ".join(cycle)


def _reach(edges: dict[str, set[str]], start: str) -> set[str]:
    seen, todo = set(), [start]
    while todo:
        for m in edges.get(todo.pop(), ()):
            if m not in seen:
                seen.add(m)
                todo.append(m)
    return seen


def test_the_env_core_imports_no_teacher_wrapper_or_agent():
    edges = graph()
    core = {n for n in edges if n == "gdqn_jax.env" or n.startswith("gdqn_jax.env.")}
    assert "gdqn_jax.env.goals" in core
    upper = ("gdqn_jax.teachers", "gdqn_jax.wrappers", "gdqn_jax.agents")
    for name in sorted(core):
        above = sorted(m for m in _reach(edges, name) if m.startswith(upper))
        assert not above, f"{name} reaches {above}"
    # the teachers sit on the env core alone
    for name in (n for n in edges if n.startswith("gdqn_jax.teachers")):
        assert not [m for m in _reach(edges, name) if m.startswith(upper[1:])], name


def _third_party(path: Path) -> set[str]:
    found = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.Import):
            found |= {a.name.split(".")[0] for a in node.names}
        elif isinstance(node, ast.ImportFrom) and not node.level and node.module:
            found.add(node.module.split(".")[0])
    return found


def test_the_env_core_names_no_gymnasium_or_pil():
    modules = _modules()
    for name, path in modules.items():
        if name == "gdqn_jax.env" or name.startswith("gdqn_jax.env."):
            assert not _third_party(path) & {"gymnasium", "PIL"}, name


def test_importing_the_env_imports_no_gymnasium_or_pil_and_registers_nothing():
    import subprocess
    import sys

    code = ("import sys, gdqn_jax.env; "
            "assert 'gymnasium' not in sys.modules and 'PIL' not in sys.modules, "
            "sorted(m for m in sys.modules if m.split('.')[0] in ('gymnasium', 'PIL')); "
            "assert not [m for m in sys.modules if m.startswith(('gdqn_jax.wrappers', "
            "'gdqn_jax.teachers', 'gdqn_jax.agents'))]; "
            "import gymnasium; "
            "assert 'gdqn_jax/AirHockeyStrike-v0' in gymnasium.registry; "
            "assert 'gdqn_jax/AirHockeyGoal-v0' in gymnasium.registry")
    subprocess.run([sys.executable, "-c", code], check=True, timeout=120)
    # and the other order: Gymnasium first, then the package
    code = ("import gymnasium, gdqn_jax; "
            "assert 'gdqn_jax/AirHockeyStrike-v0' in gymnasium.registry")
    subprocess.run([sys.executable, "-c", code], check=True, timeout=120)


def test_loading_a_policy_reaches_no_training_loop_and_the_drawing_no_run_folder():
    edges = graph()
    assert "gdqn_jax.runner" not in _reach(edges, "gdqn_jax.policy")
    for name in ("gdqn_jax.wrappers.render", "gdqn_jax.oracle.results"):
        assert "gdqn_jax.runs" not in _reach(edges, name), name
    # the trainer is handed the oracle's plans (agents.registry.make_train), it reads no file
    assert not [m for m in _reach(edges, "gdqn_jax.agents.gdqn") if m.startswith("gdqn_jax.oracle")]


def _private_crossings() -> list[str]:
    """`from gdqn_jax.m import _name` and `m._name` (m a package module bound by an import) in
    one package module naming another's private name."""
    modules = _modules()
    out = []
    for name, path in modules.items():
        package = name if path.name == "__init__.py" else name.rpartition(".")[0]
        tree = ast.parse(path.read_text())
        bound = {}  # a local name -> the package module it is
        for node in ast.walk(tree):
            if isinstance(node, ast.ImportFrom):
                base = node.module or ""
                if node.level:
                    base = ".".join(package.split(".")[: len(package.split(".")) - node.level + 1]
                                    + ([base] if base else []))
                if not base.startswith("gdqn_jax"):
                    continue
                for alias in node.names:
                    if f"{base}.{alias.name}" in modules:
                        bound[alias.asname or alias.name] = f"{base}.{alias.name}"
                    elif alias.name.startswith("_") and not alias.name.startswith("__"):
                        out.append(f"{name}: from {base} import {alias.name}")
            elif isinstance(node, ast.Import):
                bound |= {a.asname or a.name: a.name for a in node.names
                          if a.name.startswith("gdqn_jax")}
        for node in ast.walk(tree):
            if (isinstance(node, ast.Attribute) and node.attr.startswith("_")
                    and not node.attr.startswith("__") and isinstance(node.value, ast.Name)
                    and bound.get(node.value.id, name) != name):
                out.append(f"{name}: {bound[node.value.id]}.{node.attr}")
    return out


def test_no_private_name_crosses_a_module():
    assert _private_crossings() == []


def function_level_imports() -> list[str]:
    """Every import statement inside a function body of the package, as `path:line`."""
    out = []
    for path in sorted(ROOT.rglob("*.py")):
        for fn in ast.walk(ast.parse(path.read_text())):
            if isinstance(fn, (ast.FunctionDef, ast.AsyncFunctionDef)):
                out += [f"{path.relative_to(ROOT.parent)}:{node.lineno}" for node in ast.walk(fn)
                        if isinstance(node, (ast.Import, ast.ImportFrom))]
    return sorted(set(out))


def test_at_most_40_function_level_imports():
    """A function-level import keeps an optional dependency optional (matplotlib, PIL, the
    Gymnasium registration, SB3, wandb, TensorBoard) or keeps the package top level light."""
    found = function_level_imports()
    assert found, "the counter counts"
    assert len(found) <= 40, f"{len(found)} function-level imports:\n" + "\n".join(found)


def test_the_experiment_specs_ship_in_the_package():
    """`reproduce` reads its experiments from the package, and pyproject ships every one."""
    import tomllib

    from gdqn_jax.reproduce import EXPERIMENTS_DIR, load_experiment

    assert EXPERIMENTS_DIR.resolve().is_relative_to(ROOT.resolve())
    specs = sorted(EXPERIMENTS_DIR.rglob("*.json"))
    assert {p.stem for p in specs} >= {"fig-ddqn", "fig-all", "ablations", "core"}
    pyproject = tomllib.loads((ROOT.parent / "pyproject.toml").read_text())
    globs = pyproject["tool"]["setuptools"]["package-data"]["gdqn_jax"]
    for path in specs:
        assert any(path.relative_to(ROOT).match(g) for g in globs), path
    assert load_experiment("sweep-core").kind == "sweep"
