"""The house rules, checked on the source with ``ast``: ``sim`` never imports ``plume_pilot``,
nor names it in a string to run; ``plume_common`` (what both share) imports neither; the
fly command reaches no ``sim`` module; only ``plume_pilot.cli`` imports ``plume_pilot.cli``;
the run plumbing (``plume_pilot.running``) imports neither ``sim`` nor the experiment or the
campaign, and the campaign nothing of the experiment (both stand on ``running``);
``argparse`` only in the command lines (the pilot's, the SITL's own, their shared help
layout); no import cycles between modules (imports inside functions count); no module over
500 lines, and at most 15 functions over 60 lines; nothing outside ``sim`` imports a
``sim._x`` module or reads a private name of ``sim`` (its public seam for fast paths is
``sim.fastpath``). The checker is tested on planted violations too, so a pass means
something."""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parent.parent
PACKAGES = ("plume_pilot", "sim", "plume_common")
MAX_LINES = 500
# A function over this many lines (``def`` to its last line, docstring included) is long; the
# house allows a few (the kernels, the controllers), never more than MAX_LONG_FUNCTIONS.
MAX_FUNCTION_LINES = 60
MAX_LONG_FUNCTIONS = 15


def module_files(root: Path, packages: tuple[str, ...] = PACKAGES) -> dict[str, Path]:
    """Dotted module name -> file, for every .py below the packages in ``root``."""
    out: dict[str, Path] = {}
    for pkg in packages:
        for f in sorted((root / pkg).rglob("*.py")):
            parts = list(f.relative_to(root).with_suffix("").parts)
            if parts[-1] == "__init__":
                parts.pop()
            out[".".join(parts)] = f
    return out


def imported_names(mod: str, path: Path) -> set[str]:
    """Every module name ``mod`` imports, anywhere in the file (functions included):
    ``import a.b`` yields ``a.b``; ``from a import b`` yields ``a`` and ``a.b`` (b may be a
    submodule or a name). Relative imports are resolved against the package."""
    tree = ast.parse(path.read_text(), filename=str(path))
    pkg = mod if path.name == "__init__.py" else mod.rpartition(".")[0]
    names: set[str] = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            names.update(a.name for a in node.names)
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                parts = pkg.split(".")
                base = ".".join(parts[: len(parts) - node.level + 1] + ([node.module] if node.module else []))
            else:
                base = node.module or ""
            names.add(base)
            names.update(f"{base}.{a.name}" for a in node.names)
    return names


def import_graph(root: Path, packages: tuple[str, ...] = PACKAGES) -> dict[str, set[str]]:
    """Module -> the project modules it imports. ``from a import b`` depends on the module
    ``a.b`` if there is one, else on ``a``. Importing ``a.b.c`` also runs ``a`` and ``a.b``
    (their ``__init__``), so those count too, except the importer's own packages: they are
    running already when a submodule is imported, which is no cycle; an explicit
    ``from a import name`` of the importer's package still is one."""
    files = module_files(root, packages)
    graph: dict[str, set[str]] = {}
    for mod, path in files.items():
        names = imported_names(mod, path)
        # a name that has a submodule below it is only a prefix ("a" of "from a import b")
        targets = {
            n for n in names if n in files and not any(m.startswith(n + ".") and m in files for m in names)
        }
        deps: set[str] = set()
        for t in targets:
            deps.add(t)
            parts = t.split(".")
            for i in range(1, len(parts)):
                prefix = ".".join(parts[:i])
                if prefix in files and not mod.startswith(prefix + "."):
                    deps.add(prefix)
        deps.discard(mod)
        graph[mod] = deps
    return graph


def find_cycles(graph: dict[str, set[str]]) -> list[list[str]]:
    """The import cycles: one member list per strongly connected component of more than one
    module (Tarjan's algorithm, iterative)."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    on_stack: set[str] = set()
    stack: list[str] = []
    cycles: list[list[str]] = []
    counter = 0
    for start in sorted(graph):
        if start in index:
            continue
        work = [(start, iter(sorted(graph[start])))]
        index[start] = low[start] = counter
        counter += 1
        stack.append(start)
        on_stack.add(start)
        while work:
            v, it = work[-1]
            for w in it:
                if w not in index:
                    index[w] = low[w] = counter
                    counter += 1
                    stack.append(w)
                    on_stack.add(w)
                    work.append((w, iter(sorted(graph.get(w, ())))))
                    break
                if w in on_stack:
                    low[v] = min(low[v], index[w])
            else:
                work.pop()
                if work:
                    low[work[-1][0]] = min(low[work[-1][0]], low[v])
                if low[v] == index[v]:
                    comp = []
                    while True:
                        w = stack.pop()
                        on_stack.discard(w)
                        comp.append(w)
                        if w == v:
                            break
                    if len(comp) > 1:
                        cycles.append(sorted(comp))
    return cycles


# The program's entry point (``python -m plume_pilot``) is the command line's one importer.
ENTRY_POINTS = {"plume_pilot.__main__"}
# Where command lines (argparse) live: the pilot's, the SITL's own (``python -m sim.sitl``)
# and the help layout both share.
CLI_HOMES = ("plume_pilot.cli", "sim.sitl.cli", "plume_common.cli")


def _in(mod: str, pkg: str) -> bool:
    return mod == pkg or mod.startswith(pkg + ".")


# What the run plumbing stands on neither: the world, and the two runs built on it.
RUNNING_NEVER = ("sim", "plume_pilot.experiment", "plume_pilot.campaign")


def layer_violations(root: Path, packages: tuple[str, ...] = PACKAGES) -> list[str]:
    """``sim`` importing ``plume_pilot``; ``plume_common`` importing either;
    ``plume_pilot.running`` importing ``RUNNING_NEVER``; ``plume_pilot.campaign`` importing
    ``plume_pilot.experiment``;
    ``plume_pilot.cli`` imported outside ``plume_pilot.cli``; ``argparse`` outside the
    command lines (``CLI_HOMES``). One line per module and rule."""
    bad = set()
    for mod, path in module_files(root, packages).items():
        names = imported_names(mod, path)
        in_cli = mod == "plume_pilot.cli" or mod.startswith("plume_pilot.cli.")
        in_a_cli = any(mod == h or mod.startswith(h + ".") for h in CLI_HOMES)
        tops = {n.split(".")[0] for n in names}
        if (mod == "sim" or mod.startswith("sim.")) and "plume_pilot" in tops:
            bad.add(f"{mod}: sim imports plume_pilot")
        if (mod == "plume_common" or mod.startswith("plume_common.")) and tops & {"plume_pilot", "sim"}:
            bad.add(f"{mod}: plume_common imports plume_pilot or sim")
        if (
            not in_cli
            and mod not in ENTRY_POINTS
            and any(n == "plume_pilot.cli" or n.startswith("plume_pilot.cli.") for n in names)
        ):
            bad.add(f"{mod}: imports plume_pilot.cli (only plume_pilot.cli may)")
        if _in(mod, "plume_pilot.running") and any(_in(n, p) for n in names for p in RUNNING_NEVER):
            bad.add(f"{mod}: the run plumbing imports sim, the experiment or the campaign")
        if _in(mod, "plume_pilot.campaign") and any(_in(n, "plume_pilot.experiment") for n in names):
            bad.add(f"{mod}: the campaign imports the experiment (shared plumbing is plume_pilot.running)")
        if not in_a_cli and "argparse" in tops:
            bad.add(f"{mod}: uses argparse (command lines live in {', '.join(CLI_HOMES)})")
    return sorted(bad)


def reachable(graph: dict[str, set[str]], start: str) -> set[str]:
    """Every module importing ``start`` runs, directly or through others."""
    seen: set[str] = set()
    todo = [start]
    while todo:
        for dep in graph.get(todo.pop(), ()):
            if dep not in seen:
                seen.add(dep)
                todo.append(dep)
    return seen


# A real flight: the fly command and all it imports never load the simulated world.
FLIGHT_ENTRY = "plume_pilot.cli.fly"


def sim_in_flight(root: Path, packages: tuple[str, ...] = PACKAGES) -> list[str]:
    return sorted(
        m for m in reachable(import_graph(root, packages), FLIGHT_ENTRY) if m.split(".")[0] == "sim"
    )


def sim_starting_the_pilot(root: Path, packages: tuple[str, ...] = PACKAGES) -> list[str]:
    """``sim`` modules with a string (not a docstring) that names ``plume_pilot``: a command
    line or code to run, which would make the world start the pilot at run time, out of
    sight of the import rules."""
    out = []
    for mod, path in module_files(root, packages).items():
        if mod.split(".")[0] != "sim":
            continue
        tree = ast.parse(path.read_text(), filename=str(path))
        docs = {
            id(n.body[0].value)
            for n in ast.walk(tree)
            if isinstance(n, ast.Module | ast.FunctionDef | ast.AsyncFunctionDef | ast.ClassDef)
            and n.body
            and isinstance(n.body[0], ast.Expr)
        }
        for n in ast.walk(tree):
            if isinstance(n, ast.Constant) and isinstance(n.value, str) and id(n) not in docs:
                if "plume_pilot" in n.value:
                    out.append(f"{mod}:{n.lineno}: names plume_pilot")
    return out


def _private(name: str) -> bool:
    return name.startswith("_") and not (name.startswith("__") and name.endswith("__"))


def _self_privates(paths: list[Path]) -> set[str]:
    """The private attribute names read or set on ``self``/``cls`` in these files."""
    out = set()
    for path in paths:
        for n in ast.walk(ast.parse(path.read_text(), filename=str(path))):
            if (
                isinstance(n, ast.Attribute)
                and isinstance(n.value, ast.Name)
                and n.value.id in ("self", "cls")
            ):
                if _private(n.attr):
                    out.add(n.attr)
    return out


def _dotted(node: ast.expr, aliases: dict[str, str]) -> str | None:
    """``a.b.c`` with ``a`` a local name for a sim module: its dotted name, else None."""
    parts = []
    while isinstance(node, ast.Attribute):
        parts.append(node.attr)
        node = node.value
    if not isinstance(node, ast.Name) or node.id not in aliases:
        return None
    return ".".join([aliases[node.id], *reversed(parts)])


def sim_private_reach(root: Path, packages: tuple[str, ...] = PACKAGES) -> list[str]:
    """Code outside ``sim`` reaching into ``sim``'s private names: importing a ``sim._x``
    module or a ``_name`` from a sim module; reading ``m._name`` where ``m`` is a sim module
    (bound by ``import sim.x as m``, ``from sim import x`` or ``import sim.x``, read as
    ``sim.x._name``); and reading, on anything but ``self``/``cls``, a private attribute
    that sim's classes use on ``self`` (``puffs._next_release``). The AST has no types, so
    an instance's private attribute is known by its name; names the reading package's own
    classes use on ``self`` too are left out (they may be its own). Dunders are public."""
    files = module_files(root, packages)
    sim_mods = {m for m in files if m.split(".")[0] == "sim"}
    sim_attrs = _self_privates([files[m] for m in sim_mods])
    own_attrs = {
        pkg: _self_privates([p for m, p in files.items() if m.split(".")[0] == pkg]) for pkg in packages
    }
    bad = []
    for mod, path in files.items():
        top = mod.split(".")[0]
        if top == "sim":
            continue
        instance_attrs = sim_attrs - own_attrs[top]
        tree = ast.parse(path.read_text(), filename=str(path))
        aliases: dict[str, str] = {}
        for n in ast.walk(tree):
            if isinstance(n, ast.Import):
                for a in n.names:
                    parts = a.name.split(".")
                    if parts[0] != "sim":
                        continue
                    if any(_private(p) for p in parts):
                        bad.append(f"{mod}:{n.lineno}: imports {a.name}")
                    aliases[a.asname or "sim"] = a.name if a.asname else "sim"
            elif isinstance(n, ast.ImportFrom) and not n.level and n.module:
                parts = n.module.split(".")
                if parts[0] != "sim":
                    continue
                for a in n.names:
                    full = f"{n.module}.{a.name}"
                    if any(_private(p) for p in [*parts, a.name]):
                        bad.append(f"{mod}:{n.lineno}: imports {full}")
                    elif full in sim_mods:
                        aliases[a.asname or a.name] = full
        for n in ast.walk(tree):
            if not (isinstance(n, ast.Attribute) and _private(n.attr)):
                continue
            owner = _dotted(n.value, aliases)
            if owner is not None:
                bad.append(f"{mod}:{n.lineno}: reads {owner}.{n.attr}")
            elif n.attr in instance_attrs and not (
                isinstance(n.value, ast.Name) and n.value.id in ("self", "cls")
            ):
                bad.append(f"{mod}:{n.lineno}: reads {ast.unparse(n)} (a private attribute of a sim class)")
    return sorted(bad)


def oversized(root: Path, packages: tuple[str, ...] = PACKAGES, limit: int = MAX_LINES) -> list[str]:
    out = []
    for path in module_files(root, packages).values():
        n = len(path.read_text().splitlines())
        if n > limit:
            out.append(f"{path.relative_to(root)}: {n} lines > {limit}")
    return out


def long_functions(
    root: Path, packages: tuple[str, ...] = PACKAGES, limit: int = MAX_FUNCTION_LINES
) -> list[str]:
    """Every function and method (nested ones too) longer than ``limit`` lines."""
    out = []
    for path in module_files(root, packages).values():
        for n in ast.walk(ast.parse(path.read_text())):
            if isinstance(n, (ast.FunctionDef, ast.AsyncFunctionDef)):
                assert n.end_lineno is not None  # set by ast.parse
                length = n.end_lineno - n.lineno + 1
                if length > limit:
                    out.append(f"{path.relative_to(root)}:{n.lineno} {n.name}: {length} lines")
    return sorted(out)


# ---------------------------------------------------------------------------- the project
def test_layers() -> None:
    assert layer_violations(REPO) == []


def test_no_import_cycles() -> None:
    assert find_cycles(import_graph(REPO)) == []


def test_no_module_over_500_lines() -> None:
    assert oversized(REPO) == []


def test_few_functions_over_60_lines() -> None:
    long = long_functions(REPO)
    assert len(long) <= MAX_LONG_FUNCTIONS, "\n".join(long)


def test_a_flight_never_imports_sim() -> None:
    assert sim_in_flight(REPO) == []
    # Not an empty reach: the flight, the mission, the vehicle and the shared signing are in it.
    flight = reachable(import_graph(REPO), FLIGHT_ENTRY)
    assert {"plume_pilot.flight", "plume_pilot.mission", "plume_pilot.vehicle.mavlink.link"} <= flight
    assert "plume_common.signing" in flight


def test_sim_never_starts_the_pilot() -> None:
    assert sim_starting_the_pilot(REPO) == []


def test_nothing_outside_sim_reaches_into_its_private_names() -> None:
    assert sim_private_reach(REPO) == []


def test_the_checker_sees_the_project() -> None:
    graph = import_graph(REPO)
    # Known edges, so an empty result above is not an empty graph.
    assert "plume_pilot.cli.fly" in graph["plume_pilot.cli"]
    assert "plume_pilot.flight" in graph["plume_pilot.cli.fly"]  # imported inside a function
    assert "sim.sitl.process" in graph["plume_pilot.demo"]


# ---------------------------------------------------------------------------- the checker
def _write(root: Path, files: dict[str, str]) -> None:
    for rel, text in files.items():
        p = root / rel
        p.parent.mkdir(parents=True, exist_ok=True)
        p.write_text(text)


@pytest.fixture
def mini(tmp_path: Path) -> Path:
    _write(
        tmp_path,
        {
            "plume_pilot/__init__.py": "",
            "plume_pilot/a.py": "from plume_pilot import b\n",
            "plume_pilot/b.py": "def f():\n    from plume_pilot.c import g\n    return g\n",
            "plume_pilot/c.py": "from . import a\n\ndef g():\n    pass\n",
            "plume_pilot/cli/__init__.py": "import argparse\nfrom plume_pilot.cli import sub\n",
            "plume_pilot/cli/sub.py": "import argparse\n",
            "plume_pilot/lib.py": "import argparse\nfrom plume_pilot.cli import sub\n",
            "plume_pilot/__main__.py": "from plume_pilot.cli import main\n",
            "plume_pilot/other.py": "def f():\n    import plume_pilot.cli.sub\n",
            "plume_pilot/big.py": "x = 1\n" * 501,
            "plume_pilot/ok.py": "x = 1\n" * 500,
            "sim/__init__.py": "",
            "sim/world.py": "def f():\n    import plume_pilot.a\n",
            "sim/clean.py": "import numpy\nfrom sim import world\n",
            "sim/sitl/__init__.py": "",
            "sim/sitl/cli.py": "import argparse\n",
            "sim/sitl/other.py": "import argparse\n",
            "sim/shares.py": "from plume_common import keys\n",
            "plume_common/__init__.py": "",
            "plume_common/keys.py": "import hashlib\n",
            "plume_common/leans.py": "def f():\n    from sim import world\n",
            "plume_pilot/running/__init__.py": "",
            "plume_pilot/running/pool.py": "from sim import kernels\n",
            "plume_pilot/running/store.py": "from plume_pilot.experiment.spec import Spec\n",
            "plume_pilot/running/files.py": "import numpy\nfrom plume_common import keys\n",
            "plume_pilot/campaign/__init__.py": "",
            "plume_pilot/campaign/run.py": "def f():\n    from plume_pilot.experiment import workers\n",
            "plume_pilot/campaign/store.py": "from plume_pilot.running import files\n",
            "plume_pilot/experiment/__init__.py": "",
            "plume_pilot/experiment/spec.py": "from plume_pilot.running import files\n",
        },
    )
    return tmp_path


def test_checker_finds_a_cycle_through_a_function_level_and_a_relative_import(mini: Path) -> None:
    assert find_cycles(import_graph(mini)) == [["plume_pilot.a", "plume_pilot.b", "plume_pilot.c"]]


def test_checker_finds_a_two_module_cycle(tmp_path: Path) -> None:
    _write(
        tmp_path, {"sim/__init__.py": "", "sim/x.py": "import sim.y\n", "sim/y.py": "from sim.x import z\n"}
    )
    assert find_cycles(import_graph(tmp_path)) == [["sim.x", "sim.y"]]
    (tmp_path / "sim" / "y.py").write_text("import numpy\n")
    assert find_cycles(import_graph(tmp_path)) == []


def test_checker_finds_layer_violations(mini: Path) -> None:
    HOMES = "plume_pilot.cli, sim.sitl.cli, plume_common.cli"
    assert layer_violations(mini) == [
        "plume_common.leans: plume_common imports plume_pilot or sim",
        "plume_pilot.campaign.run: the campaign imports the experiment (shared plumbing is "
        "plume_pilot.running)",
        "plume_pilot.lib: imports plume_pilot.cli (only plume_pilot.cli may)",
        f"plume_pilot.lib: uses argparse (command lines live in {HOMES})",
        "plume_pilot.other: imports plume_pilot.cli (only plume_pilot.cli may)",
        "plume_pilot.running.pool: the run plumbing imports sim, the experiment or the campaign",
        "plume_pilot.running.store: the run plumbing imports sim, the experiment or the campaign",
        f"sim.sitl.other: uses argparse (command lines live in {HOMES})",
        "sim.world: sim imports plume_pilot",
    ]


def test_checker_finds_oversized_modules(mini: Path) -> None:
    assert oversized(mini) == ["plume_pilot/big.py: 501 lines > 500"]


def test_checker_finds_long_functions(tmp_path: Path) -> None:
    body = "    x = 1\n"
    nested = "def outer():\n    def inner():\n" + "        x = 1\n" * 60 + "    return inner\n"
    _write(
        tmp_path,
        {
            "plume_pilot/__init__.py": "",
            "plume_pilot/f.py": "def long():\n" + body * 60 + "\n\ndef short():\n" + body * 59,
            "sim/__init__.py": "",
            "sim/g.py": "class C:\n    def m(self):\n" + "        x = 1\n" * 61 + "\n\n" + nested,
        },
    )
    assert long_functions(tmp_path) == [
        "plume_pilot/f.py:1 long: 61 lines",
        "sim/g.py:2 m: 62 lines",
        "sim/g.py:66 outer: 63 lines",
        "sim/g.py:67 inner: 61 lines",
    ]


def test_checker_package_init_and_its_submodules(tmp_path: Path) -> None:
    # pkg/__init__ imports its submodules; a submodule importing a sibling through the
    # package (or anything else of the package's parents) is no cycle...
    _write(
        tmp_path,
        {
            "sim/__init__.py": "",
            "sim/pkg/__init__.py": "from sim.pkg import a, b\n",
            "sim/pkg/a.py": "from sim.pkg import b\nfrom sim import pkg as _p\n",
            "sim/pkg/b.py": "import sim.pkg.c\n",
            "sim/pkg/c.py": "",
        },
    )
    assert find_cycles(import_graph(tmp_path)) == []
    # ...but one taking a name the package's __init__ defines is.
    (tmp_path / "sim" / "pkg" / "c.py").write_text("from sim.pkg import NAME\n")
    assert find_cycles(import_graph(tmp_path)) == [["sim.pkg", "sim.pkg.a", "sim.pkg.b", "sim.pkg.c"]]


def test_checker_follows_a_flight_through_a_function_level_import(tmp_path: Path) -> None:
    _write(
        tmp_path,
        {
            "plume_pilot/__init__.py": "",
            "plume_pilot/cli/__init__.py": "",
            "plume_pilot/cli/fly.py": "def run():\n    from plume_pilot import flight\n",
            "plume_pilot/flight.py": "import plume_pilot.keys\n",
            "plume_pilot/keys.py": "from sim.sitl import link\n",
            "sim/__init__.py": "",
            "sim/sitl/__init__.py": "",
            "sim/sitl/link.py": "",
        },
    )
    assert sim_in_flight(tmp_path) == ["sim", "sim.sitl", "sim.sitl.link"]
    (tmp_path / "plume_pilot" / "keys.py").write_text("import hashlib\n")
    assert sim_in_flight(tmp_path) == []


def test_checker_finds_sim_starting_the_pilot(tmp_path: Path) -> None:
    _write(
        tmp_path,
        {
            "sim/__init__.py": '"""Never imports plume_pilot."""\n',
            "sim/run.py": 'def f():\n    """plume_pilot is fine in a docstring."""\n'
            '    return ["python", "-m", "plume_pilot.cli", "sitl"]\n',
        },
    )
    assert sim_starting_the_pilot(tmp_path) == ["sim.run:3: names plume_pilot"]


def test_checker_finds_reaches_into_sim_private_names(tmp_path: Path) -> None:
    _write(
        tmp_path,
        {
            "sim/__init__.py": "",
            "sim/_hidden.py": "def f():\n    pass\n",
            "sim/plume.py": "_BAND = 1.0\nBAND = 1.0\n\nclass Field:\n"
            "    def __init__(self):\n        self._next = 0\n        self._own = 0\n",
            "sim/inside.py": "from sim import _hidden, plume\nx = plume._BAND\n",
            "plume_pilot/__init__.py": "",
            "plume_pilot/fast.py": "from sim._hidden import f\n"
            "from sim import _hidden\n"
            "from sim.plume import _BAND\n"
            "import sim.plume as pm\n"
            "from sim import plume\n"
            "import sim.plume\n"
            "a = pm._BAND\n"
            "b = plume._BAND\n"
            "c = sim.plume._BAND\n"
            "def g(field):\n    return field._next\n",
            "plume_pilot/clean.py": "import sim.plume as pm\nfrom sim import plume\n"
            "from sim.plume import Field\n"
            "a = pm.BAND + plume.BAND\nb = pm.__name__\n"
            "class Own:\n    def __init__(self, other):\n        self._own = other._own\n",
        },
    )
    assert sim_private_reach(tmp_path) == [
        "plume_pilot.fast:11: reads field._next (a private attribute of a sim class)",
        "plume_pilot.fast:1: imports sim._hidden.f",
        "plume_pilot.fast:2: imports sim._hidden",
        "plume_pilot.fast:3: imports sim.plume._BAND",
        "plume_pilot.fast:7: reads sim.plume._BAND",
        "plume_pilot.fast:8: reads sim.plume._BAND",
        "plume_pilot.fast:9: reads sim.plume._BAND",
    ]
    # The same file made public is clean.
    (tmp_path / "plume_pilot" / "fast.py").write_text(
        "from sim import plume\nimport sim.plume\na = plume.BAND + sim.plume.BAND\n"
    )
    assert sim_private_reach(tmp_path) == []
