"""The package's layout: the library (``safedec_env``) never loads the SafeNav study
(``safedec_env.nav``), and no two modules import each other, directly or around a circle."""

import ast
import json
import subprocess
import sys
from pathlib import Path

import safedec_env

PACKAGE = Path(safedec_env.__file__).resolve().parent


def _module_name(path: Path) -> str:
    parts = list(path.relative_to(PACKAGE.parent).with_suffix("").parts)
    if parts[-1] == "__init__":
        parts.pop()
    return ".".join(parts)


def _modules():
    return sorted(_module_name(p) for p in PACKAGE.rglob("*.py"))


def library_modules():
    # __main__ runs the command line when imported
    return [m for m in _modules() if not m.startswith("safedec_env.nav") and m != "safedec_env.__main__"]


def test_the_lists_cover_both_parts():
    library = library_modules()
    assert {"safedec_env", "safedec_env.wrapper", "safedec_env.cli", "safedec_env.render"} <= set(library)
    assert {"safedec_env.nav.eval", "safedec_env.nav.envs.safenav"} <= set(_modules()) - set(library)


def _study_modules_after(code: str) -> list:
    """The ``safedec_env.nav`` modules loaded after running ``code`` in a fresh interpreter."""
    code += "\nimport json, sys\nprint(json.dumps(sorted(m for m in sys.modules if m.startswith('safedec_env.nav'))))\n"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    return json.loads(out.stdout.strip().splitlines()[-1])


def test_importing_the_library_loads_nothing_of_the_study():
    assert _study_modules_after(f"import importlib\nfor name in {library_modules()!r}: importlib.import_module(name)") == []


def test_safenav_is_registered_by_name_and_made_from_the_study():
    import gymnasium as gym

    assert gym.spec("safedec_env/SafeNav-v0").entry_point == "safedec_env.nav.envs.safenav:SafeNavEnv"
    assert _study_modules_after("import gymnasium as gym, safedec_env\ngym.spec('safedec_env/SafeNav-v0')") == []


def test_the_check_command_loads_nothing_of_the_study():
    assert _study_modules_after("from safedec_env.cli import main\nmain(['check', 'G (x > 0)', '--variables', 'x'])") == []


def _imports(path: Path, name: str):
    """Every module of the package that ``path`` imports, at its top or inside a function."""
    package = name if path.name == "__init__.py" else name.rpartition(".")[0]
    found = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.Import):
            found.update(alias.name for alias in node.names)
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.rsplit(".", node.level - 1)[0] if node.level > 1 else package
                target = f"{base}.{node.module}" if node.module else base
            else:
                target = node.module or ""
            found.add(target)
            # `from safedec_env.nav import eval` imports the module safedec_env.nav.eval
            found.update(f"{target}.{alias.name}" for alias in node.names)
    modules = set(_modules())
    return {m for m in found if m in modules and m != name}


def test_no_import_circle():
    graph = {name: _imports(PACKAGE.parent.joinpath(*name.split(".")).with_suffix(".py")
                            if (PACKAGE.parent.joinpath(*name.split(".")).with_suffix(".py")).is_file()
                            else PACKAGE.parent.joinpath(*name.split("."), "__init__.py"), name)
             for name in _modules()}
    # a package's __init__ is loaded by every import of its modules: the edges that matter are between modules
    for name in graph:
        graph[name] = {m for m in graph[name] if not name.startswith(m + ".")}
    state, circles = {}, []

    def visit(node, path):
        state[node] = "open"
        for nxt in sorted(graph[node]):
            if state.get(nxt) == "open":
                circles.append(path[path.index(nxt):] + [nxt])
            elif nxt not in state:
                visit(nxt, path + [nxt])
        state[node] = "done"

    for name in sorted(graph):
        if name not in state:
            visit(name, [name])
    assert circles == []


def test_the_library_files_and_the_wrapper_class_stay_small():
    sizes = {p.name: len(p.read_text().splitlines()) for p in PACKAGE.glob("*.py")}
    assert {name: n for name, n in sizes.items() if n > 800} == {}
    tree = ast.parse((PACKAGE / "wrapper.py").read_text())
    (cls,) = [n for n in tree.body if isinstance(n, ast.ClassDef) and n.name == "SafeDecWrapper"]
    assert cls.end_lineno - cls.lineno + 1 < 300
