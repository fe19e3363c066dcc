"""The floors hold: the core is a light library, and each floor imports only the floors below it.

    cli/ -> pipeline/ -> formats/ -> armtrack/ (the core)

The core imports neither formats, pipeline nor cli (nor click, mcap, pandas or matplotlib);
formats import neither pipeline nor cli (nor matplotlib); the pipeline does not import the cli;
and no module imports itself round a circle. Checked on the source (every import, also those
inside functions) and at run time (every module imports on its own).
"""

from __future__ import annotations

import ast
import subprocess
import sys
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
#: source folder -> (package, the packages it must not import)
FLOORS = {
    "armtrack": ("armtrack", ("armtrack.formats", "armtrack.pipeline", "armtrack.cli", "click", "mcap", "pandas",
                              "matplotlib", "pyarrow", "serial")),
    "formats": ("armtrack.formats", ("armtrack.pipeline", "armtrack.cli", "click", "matplotlib")),
    "pipeline": ("armtrack.pipeline", ("armtrack.cli", "click")),
    "cli": ("armtrack.cli", ()),
}


def _modules() -> dict[str, Path]:
    mods = {}
    for folder, (package, _) in FLOORS.items():
        for path in sorted((REPO / folder).rglob("*.py")):
            parts = list(path.relative_to(REPO / folder).with_suffix("").parts)
            if parts[-1] == "__init__":
                parts = parts[:-1]
            mods[".".join([package, *parts])] = path
    return mods


MODULES = _modules()


def _imports(path: Path) -> set[str]:
    """Every module ``path`` imports, anywhere in it (absolute names)."""
    found = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.Import):
            found |= {a.name for a in node.names}
        elif isinstance(node, ast.ImportFrom) and node.module and not node.level:
            for a in node.names:
                full = f"{node.module}.{a.name}"
                found.add(full if full in MODULES else node.module)
        elif isinstance(node, ast.ImportFrom) and node.level:
            pytest.fail(f"{path}: a relative import; armtrack imports by absolute name")
    return found


def _floor(module: str) -> str:
    for folder, (package, _) in sorted(FLOORS.items(), key=lambda kv: -len(kv[1][0])):
        if module == package or module.startswith(package + "."):
            return folder
    raise AssertionError(module)


def test_the_layout_is_what_the_floors_say():
    assert len(MODULES) > 80
    for wing in ("fusion", "calibration", "kinematics", "simulation", "device"):
        assert f"armtrack.{wing}" in MODULES
    for part in ("mcap", "wire", "tables"):
        assert f"armtrack.formats.{part}" in MODULES
    assert "armtrack.pipeline.report" in MODULES


@pytest.mark.parametrize("module", sorted(MODULES))
def test_each_floor_imports_only_the_floors_below_it(module):
    forbidden = FLOORS[_floor(module)][1]
    bad = sorted(m for m in _imports(MODULES[module])
                 if any(m == f or m.startswith(f + ".") for f in forbidden))
    assert not bad, f"{module} ({MODULES[module].relative_to(REPO)}) imports {bad}"


def test_no_module_imports_itself_round_a_circle():
    graph = {m: {d for d in _imports(p) if d in MODULES and d != m} for m, p in MODULES.items()}
    state: dict[str, int] = {}  # 1: on the path, 2: done

    def visit(m, path):
        state[m] = 1
        for d in sorted(graph[m]):
            if state.get(d) == 1:
                cycle = path[path.index(d):] + [d]
                pytest.fail("circular imports: " + " -> ".join(cycle))
            if d not in state:
                visit(d, path + [d])
        state[m] = 2

    for m in sorted(graph):
        if m not in state:
            visit(m, [m])


def test_every_module_imports_on_its_own_and_the_core_loads_no_heavy_package():
    # one fresh interpreter: each module imported with armtrack forgotten before it, so an import
    # that works only after another module was loaded fails here
    core = sorted(m for m in MODULES if _floor(m) == "armtrack")
    code = (
        "import importlib, sys\n"
        f"mods = {core + sorted(set(MODULES) - set(core))!r}\n"
        "heavy = ('click', 'mcap', 'pandas', 'matplotlib', 'armtrack.formats', 'armtrack.pipeline', 'armtrack.cli')\n"
        "for m in mods:\n"
        "    for k in [k for k in sys.modules if k == 'armtrack' or k.startswith('armtrack.')]:\n"
        "        del sys.modules[k]\n"
        "    importlib.import_module(m)\n"
        "    if not m.startswith(('armtrack.formats', 'armtrack.pipeline', 'armtrack.cli')):\n"
        "        bad = [h for h in heavy if h in sys.modules]\n"
        "        if bad:\n"
        "            raise SystemExit(f'{m} loads {bad}')\n"
        "print('ok')\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd="/")
    assert out.returncode == 0, out.stderr[-2000:]
    assert out.stdout.strip() == "ok"


def test_console_script_version():
    out = subprocess.run(["armtrack", "--version"], capture_output=True, text=True, check=True, cwd="/")
    from armtrack import __version__

    assert out.stdout.strip() == f"armtrack, version {__version__}"


def test_every_package_is_installed():
    """A sub-package left out of pyproject.toml's list imports from the checkout and is missing
    from a user's install: every folder with an __init__.py is listed."""
    import tomllib

    listed = set(tomllib.loads((REPO / "pyproject.toml").read_text())["tool"]["setuptools"]["packages"])
    found = set()
    for folder, (package, _) in FLOORS.items():
        for init in (REPO / folder).rglob("__init__.py"):
            parts = init.parent.relative_to(REPO / folder).parts
            found.add(".".join((package, *parts)))
    assert found - listed == set()
