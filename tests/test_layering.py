"""Who may import whom (the architecture, README.md "Layout"): the firmware never imports the
simulator or the tools, the pure core imports neither ``can`` nor a clock; shared definitions
live on the firmware side."""

from __future__ import annotations

import ast
import functools
import re
from pathlib import Path

from stickslip_fw.wire import drive_status
from stickslip_fw.wire.codec import Codec

ROOT = Path(__file__).resolve().parents[1]


def _imports(path: Path) -> set[str]:
    out: set[str] = set()
    for node in ast.walk(ast.parse(path.read_text(), str(path))):
        if isinstance(node, ast.Import):
            out.update(a.name.split(".")[0] for a in node.names)
        elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
            out.add(node.module.split(".")[0])
    return out


def test_firmware_never_imports_sim_or_tools() -> None:
    bad = {str(p.relative_to(ROOT)): sorted(_imports(p) & {"stickslip_sim", "stickslip_cli"})
           for p in (ROOT / "firmware").rglob("*.py")}
    assert {k: v for k, v in bad.items() if v} == {}


def _py(folder: str) -> list[Path]:
    return sorted((ROOT / folder).rglob("*.py"))


def test_the_simulation_never_starts_or_imports_the_cli() -> None:
    """Under sim_wheel no ``stickslip_cli`` import and no ``-m stickslip_cli`` (nor the
    module's name as a string a command line could be built from): the harnesses start the
    library entry points (issue 25, item 3)."""
    imports = {str(p.relative_to(ROOT)) for p in _py("sim_wheel")
               if "stickslip_cli" in _imports(p)}
    strings = {f"{p.relative_to(ROOT)}:{n.lineno}" for p in _py("sim_wheel")
               for n in ast.walk(ast.parse(p.read_text(), str(p)))
               if isinstance(n, ast.Constant) and isinstance(n.value, str)
               and re.fullmatch(r"\s*(-m\s+)?stickslip_cli(\.__main__|\.main)?\s*", n.value)}
    grep = {f"{p.relative_to(ROOT)}:{i}" for p in [*_py("sim_wheel"), *_py("firmware")]
            for i, line in enumerate(p.read_text().splitlines(), 1)
            if re.search(r"-m\W+stickslip_cli", line)}
    assert (imports, strings, grep) == (set(), set(), set())


def test_the_cli_check_finds_a_cli_start(tmp_path: Path) -> None:
    """The string rule above catches the command line launch.py used to build."""
    src = 'import sys\ncmd = [sys.executable, "-m", "stickslip_cli", "run"]\n'
    tree = ast.parse(src)
    hits = [n.value for n in ast.walk(tree) if isinstance(n, ast.Constant)
            and isinstance(n.value, str)
            and re.fullmatch(r"\s*(-m\s+)?stickslip_cli(\.__main__|\.main)?\s*", n.value)]
    assert hits == ["stickslip_cli"]


def test_the_cli_is_click_only() -> None:
    """Click lives in the CLI alone, and every CLI module is click code (options, a library
    call, printing): a click-free module there is library code that belongs to the package
    it serves (issue 25, item 3)."""
    lib = {str(p.relative_to(ROOT)) for d in ("firmware", "sim_wheel", "dbc") for p in _py(d)
           if "click" in _imports(p)}
    assert lib == set()
    clickless = {p.name for p in _py("tools")
                 if "click" not in _imports(p) and p.name not in ("__init__.py", "__main__.py")}
    assert clickless == set()


def test_the_harness_children_are_library_entry_points() -> None:
    """launch.py's daemon, emulator and logger commands run packages' ``-m`` entries that
    exist (each a ``__main__``), with the options as one JSON object."""
    import importlib.util
    import json
    import sys

    from stickslip_sim.harness import launch

    for cmd, module in ((launch.daemon_cmd(duration=1.0), "stickslip_fw.runtime"),
                        (launch.emulator_cmd(plant="wheel"), "stickslip_sim.emulate"),
                        (launch.logger_cmd("x.blf"), "stickslip_fw.buslog")):
        assert cmd[:3] == [sys.executable, "-m", module]
        assert isinstance(json.loads(cmd[3]), dict)
        spec = importlib.util.find_spec(module)
        assert spec is not None and spec.origin is not None
        main = Path(spec.origin)
        main = main.parent / "__main__.py" if main.name == "__init__.py" else main
        assert "child_main(" in main.read_text(), module


def test_core_is_pure() -> None:
    bad = {str(p.relative_to(ROOT)): sorted(_imports(p) & {"can", "time", "threading"})
           for p in (ROOT / "firmware" / "stickslip_fw" / "core").rglob("*.py")}
    assert {k: v for k, v in bad.items() if v} == {}


def test_drive_status_bits_are_the_dbc_comment() -> None:
    """DRIVE_FEEDBACK status: 'Bit 0 enabled, bit 1 fault, bit 2 command timeout ..., bit 3
    torque limited' in the DBC; the one definition of the bits says the same."""
    sig = Codec().db.get_message_by_name("DRIVE_FEEDBACK_1").get_signal_by_name("status")
    text = str(sig.comment).lower()
    bits = {int(b): what for b, what in re.findall(r"bit (\d) ([a-z ]+?)(?: \(|,|$)", text)}
    assert bits == {0: "enabled", 1: "fault", 2: "command timeout", 3: "torque limited"}
    assert drive_status.STATUS_ENABLED == 1 << 0
    assert drive_status.STATUS_FAULT == 1 << 1
    assert drive_status.STATUS_TIMEOUT == 1 << 2
    assert drive_status.STATUS_TORQUE_LIMITED == 1 << 3


def test_nmt_numbers_are_canopens() -> None:
    """Our NMT names are canopen's numbers."""
    from canopen.nmt import NMT_COMMANDS, NMT_STATES
    from stickslip_fw.wire import nmt

    for name, value in (("INITIALISING", nmt.INITIALISING), ("STOPPED", nmt.STOPPED),
                        ("OPERATIONAL", nmt.OPERATIONAL),
                        ("PRE-OPERATIONAL", nmt.PRE_OPERATIONAL)):
        assert NMT_STATES[value] == name
    assert (NMT_COMMANDS["OPERATIONAL"], NMT_COMMANDS["STOPPED"], NMT_COMMANDS["PRE-OPERATIONAL"],
            NMT_COMMANDS["RESET"], NMT_COMMANDS["RESET COMMUNICATION"]) == (
        nmt.START, nmt.STOP, nmt.ENTER_PRE_OPERATIONAL, nmt.RESET_NODE, nmt.RESET_COMMUNICATION)


def test_harnesses_do_not_ask_which_drive_protocol() -> None:
    """Both ends of a protocol come from stickslip_sim.drives.protocol: no harness compares the
    profile's name or checks an emulator node's class; no type or tuple repeats the registry's
    names (``Literal["native", ...]``, ``("native",)``): the choices are the registry's."""
    from stickslip_fw.config import DrivesConfig
    from stickslip_fw.profiles.registry import DEFAULT_PROFILE, PROFILES
    from stickslip_sim.drives.protocol import PROTOCOLS
    from stickslip_sim.harness.faults.matrix import PROFILE_ROWS

    assert tuple(PROTOCOLS) == PROFILES == tuple(PROFILE_ROWS)
    assert DrivesConfig().profile == DEFAULT_PROFILE
    names = "|".join(map(re.escape, PROFILES))
    pat = re.compile(r"profile\s*[!=]=\s*['\"]|isinstance\([^)]*(DriveEmulatorNode|Cia402Drive)"
                     rf"""|Literal\[[^\]]*["']({names})["']|\(\s*["']({names})["'],\s*\)""")
    bad = [f"{p.relative_to(ROOT)}:{i}" for d in ("sim_wheel", "tools", "firmware")
           for p in (ROOT / d).rglob("*.py")
           for i, line in enumerate(p.read_text().splitlines(), 1) if pat.search(line)]
    assert bad == []


# ----------------------------------------------------------------------------- import loops

_TOPS = {"stickslip_fw": "firmware", "stickslip_sim": "sim_wheel", "stickslip_cli": "tools",
         "stickslip_dbc": "dbc"}


def _modules() -> dict[str, Path]:
    """Every module of the project's packages: dotted name -> file (folder path = import)."""
    out = {}
    for top, folder in _TOPS.items():
        base = ROOT / folder
        for p in (base / top).rglob("*.py"):
            parts = list(p.relative_to(base).with_suffix("").parts)
            if parts[-1] == "__init__":
                parts.pop()
            out[".".join(parts)] = p
    return out


def _type_checking_lines(tree: ast.AST) -> set[int]:
    """Lines inside ``if TYPE_CHECKING:`` blocks (never executed)."""
    lines: set[int] = set()
    for n in ast.walk(tree):
        if isinstance(n, ast.If) and "TYPE_CHECKING" in ast.unparse(n.test):
            for b in n.body:
                lines.update(range(b.lineno, (b.end_lineno or b.lineno) + 1))
    return lines


@functools.cache
def import_graph(include_type_checking: bool = False) -> dict[str, set[str]]:
    """module -> the project modules it imports when it runs (module level and inside
    functions; ``if TYPE_CHECKING:`` imports only with ``include_type_checking``)."""
    mods = _modules()
    graph: dict[str, set[str]] = {m: set() for m in mods}
    for m, p in mods.items():
        tree = ast.parse(p.read_text(), str(p))
        skip = set() if include_type_checking else _type_checking_lines(tree)
        for n in ast.walk(tree):
            if getattr(n, "lineno", None) in skip:
                continue
            targets: list[str] = []
            if isinstance(n, ast.Import):
                targets = [a.name for a in n.names]
            elif isinstance(n, ast.ImportFrom) and n.module:
                assert n.level == 0, f"{p}: relative import (the project imports absolutely)"
                targets = [f"{n.module}.{a.name}" if f"{n.module}.{a.name}" in mods
                           else n.module for a in n.names]
            graph[m].update(t for t in targets if t in mods and t != m)
    return graph


def _cycles(graph: dict[str, set[str]]) -> list[list[str]]:
    """The strongly connected components with more than one module (Tarjan)."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on: set[str] = set()
    out: list[list[str]] = []

    def visit(v: str) -> None:
        index[v] = low[v] = len(index)
        stack.append(v)
        on.add(v)
        for w in graph[v]:
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            comp = []
            while True:
                w = stack.pop()
                on.discard(w)
                comp.append(w)
                if w == v:
                    break
            if len(comp) > 1:
                out.append(sorted(comp))

    for v in graph:
        if v not in index:
            visit(v)
    return out


def test_no_import_loops_between_the_projects_modules() -> None:
    """No loop at run time, nor counting ``if TYPE_CHECKING:`` imports (the CiA 402
    emulator's services see the node through ``drives/cia402/context.py``)."""
    assert _cycles(import_graph()) == []
    assert _cycles(import_graph(include_type_checking=True)) == []


def test_the_loop_check_finds_a_loop() -> None:
    g = {"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": {"a"}}
    assert _cycles(g) == [["a", "b", "c"]]
    assert len(import_graph()) > 100  # it read the tree


def test_no_package_imports_a_package_above_it() -> None:
    """The floors: cli -> sim -> firmware -> dbc; nothing runs back up."""
    floor = {"stickslip_dbc": 0, "stickslip_fw": 1, "stickslip_sim": 2, "stickslip_cli": 3}
    up = [(m, t) for m, ts in import_graph(include_type_checking=True).items() for t in ts
          if floor[t.split(".")[0]] > floor[m.split(".")[0]]]
    assert up == []


# No folder loop is left: the last one (stickslip_sim.harness.realtime used the stairs' stop rule
# while the stairs climbs use harness/lockstep.py) ended when the rule, a module without
# MuJoCo, moved to plants/climb.py, below both. The test fails if a loop appears.
KNOWN_FOLDER_LOOPS: dict[tuple[str, str], set[tuple[str, str]]] = {}


def _folder(module: str) -> str:
    """The folder of a module: its package's first-level sub-package or module
    (``stickslip_fw.runtime``, ``stickslip_fw.config``, ``stickslip_sim.harness``)."""
    return ".".join(module.split(".")[:2])


def folder_loops(graph: dict[str, set[str]]) -> dict[tuple[str, str], set[tuple[str, str]]]:
    """(folder a, folder b), a < b, that import each other: the imports from a into b."""
    edges: dict[tuple[str, str], set[tuple[str, str]]] = {}
    for m, ts in graph.items():
        for t in ts:
            a, b = _folder(m), _folder(t)
            if a != b:
                edges.setdefault((a, b), set()).add((m, t))
    return {(a, b): e for (a, b), e in edges.items() if a < b and (b, a) in edges}


def test_no_import_loops_between_folders() -> None:
    """config <-> runtime is gone (the config imports stickslip_fw.busnames and
    stickslip_fw.files, below both); no other loop between folders."""
    assert folder_loops(import_graph(include_type_checking=True)) == KNOWN_FOLDER_LOOPS


def test_the_folder_loop_check_finds_a_loop() -> None:
    g = {"p.a.x": {"p.b.y"}, "p.b.y": set(), "p.b.z": {"p.a.w"}, "p.a.w": set()}
    assert folder_loops(g) == {("p.a", "p.b"): {("p.a.x", "p.b.y")}}
