"""The dependency rules, checked on the real tree and shown to catch planted bad files (CPython).

Board modules (protocol/, portable/, firmware/*) run on MicroPython: they import only what it has,
their own package or board directory, never sim/ (not even the MicroPython emulators in sim/hw,
which are test doubles, not board code) and nothing host-side. sim/hw itself must stay
MicroPython-compatible. The host packages pi/ and vision_server/ never import sim, bench or tools.
"""

import ast
import pathlib
import shutil

import pytest

ROOT = pathlib.Path(__file__).resolve().parent.parent
SHARED_DIRS = ("protocol", "portable")  # packages shared by the boards and the host
BOARD_DIRS = ("firmware/chassis_esp32", "firmware/lift_imu_esp32")  # flat on each board
EMULATOR_DIRS = ("sim/hw",)  # MicroPython stand-ins for the boards' hardware (flat)
HOST_DIRS = ("pi", "vision_server")
HOST_FORBIDDEN = {"sim", "bench", "tools", "tests"}
# Modules of the MicroPython ESP32 and unix builds that the portable code may use.
MICROPYTHON_MODULES = {
    "array",
    "binascii",
    "collections",
    "errno",
    "gc",
    "hashlib",
    "io",
    "json",
    "machine",
    "math",
    "micropython",
    "os",
    "select",
    "struct",
    "sys",
    "time",
    "uctypes",
    "random",
}
SHARED = set(SHARED_DIRS)
HOST_ONLY_PACKAGES = {"pi", "vision_server", "sim", "bench", "tools", "tests"}


def _imports(path):
    tree = ast.parse(path.read_text(), str(path))
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            for a in node.names:
                yield node.lineno, a.name
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                yield node.lineno, "." * node.level + (node.module or "")
            else:
                yield node.lineno, node.module


def _stems(root, dirs):
    return {p.stem for d in dirs for p in (root / d).glob("*.py")}


def _syntax_problems(path, where):
    """Things that parse on CPython but fail on the unix port (field notes)."""
    bad = []
    for node in ast.walk(ast.parse(path.read_text())):
        at = "%s:%d" % (where, getattr(node, "lineno", 0))
        if isinstance(node, ast.Match):
            bad.append(at + " match statement")
        if isinstance(node, (ast.FunctionDef, ast.Lambda)) and node.args.posonlyargs:
            bad.append(at + " positional-only parameters")
        if isinstance(node, ast.Attribute) and node.attr in ("monotonic", "perf_counter"):
            bad.append(at + " time.%s" % node.attr)
        if isinstance(node, ast.AnnAssign) or (
            isinstance(node, ast.FunctionDef)
            and (node.returns or any(a.annotation for a in node.args.args))
        ):
            bad.append(at + " annotations (typing is not there at runtime)")
    return bad


def check(root):
    """Every violation of the dependency rules under root, one 'file:line what' string each."""
    root = pathlib.Path(root)
    board = _stems(root, BOARD_DIRS)
    emulators = _stems(root, EMULATOR_DIRS)
    bad = []

    def micropython_file(path, allowed):
        where = str(path.relative_to(root))
        for line, name in _imports(path):
            top = name.split(".")[0]
            if name.startswith("."):
                bad.append("%s:%d relative import %s (boards are flat)" % (where, line, name))
            elif top in HOST_ONLY_PACKAGES:
                bad.append("%s:%d imports host-side %s" % (where, line, name))
            elif top in emulators and top not in allowed:
                bad.append("%s:%d imports the sim/hw emulator %s" % (where, line, name))
            elif top not in allowed:
                bad.append(
                    "%s:%d imports %s (not MicroPython's, nor its own)" % (where, line, name)
                )
        bad.extend(_syntax_problems(path, where))

    for d in SHARED_DIRS:
        for path in sorted((root / d).rglob("*.py")):
            micropython_file(path, MICROPYTHON_MODULES | SHARED)  # never board or sim code
    for d in BOARD_DIRS:
        own = _stems(root, (d,))
        for path in sorted((root / d).glob("*.py")):
            micropython_file(path, MICROPYTHON_MODULES | SHARED | own)
    for d in EMULATOR_DIRS:
        for path in sorted((root / d).glob("*.py")):
            micropython_file(path, MICROPYTHON_MODULES | SHARED | board | emulators)
    for d in HOST_DIRS:
        for path in sorted((root / d).rglob("*.py")):
            where = str(path.relative_to(root))
            for line, name in _imports(path):
                if name.split(".")[0] in HOST_FORBIDDEN:
                    bad.append("%s:%d host package imports %s" % (where, line, name))
    return bad


def test_the_tree_follows_the_dependency_rules():
    bad = check(ROOT)
    assert not bad, "\n".join(bad)


def _copy(tmp_path):
    for d in SHARED_DIRS + BOARD_DIRS + EMULATOR_DIRS + HOST_DIRS:
        shutil.copytree(ROOT / d, tmp_path / d, ignore=shutil.ignore_patterns("__pycache__"))
    return tmp_path


PLANTED = {
    "firmware/chassis_esp32/bad_emulator.py": ("import bno086\n", "sim/hw emulator bno086"),
    "firmware/lift_imu_esp32/bad_sim.py": ("from sim.hw import machine\n", "host-side sim.hw"),
    "firmware/lift_imu_esp32/bad_other_board.py": ("import drive\n", "imports drive"),
    "protocol/bad_numpy.py": ("import numpy\n", "imports numpy"),
    "portable/bad_board.py": ("from chassis_board import Drive\n", "imports chassis_board"),
    "portable/bad_match.py": ("match 1:\n    case 1:\n        pass\n", "match statement"),
    "sim/hw/bad_typing.py": ("def f(x: int):\n    return x\n", "annotations"),
    "sim/hw/bad_host.py": ("from pi import ekf\n", "host-side pi"),
    "pi/bad_sim.py": ("from sim.plots import trajectory_plot\n", "imports sim.plots"),
    "vision_server/bad_bench.py": ("def f():\n    import bench.vision_bench\n", "imports bench"),
    "pi/sub/bad_tools.py": ("import tools.command\n", "imports tools.command"),
}


@pytest.mark.parametrize("rel", sorted(PLANTED))
def test_the_check_catches_a_planted_bad_file(tmp_path, rel):
    root = _copy(tmp_path)
    before = set(check(root))
    text, why = PLANTED[rel]
    (root / rel).parent.mkdir(parents=True, exist_ok=True)
    (root / rel).write_text(text)
    new = [b for b in check(root) if b not in before]
    assert new and all(b.startswith(rel + ":") for b in new), new
    assert any(why in b for b in new), new


def test_the_check_accepts_what_the_rules_allow(tmp_path):
    root = _copy(tmp_path)
    before = set(check(root))
    ok = {
        "firmware/chassis_esp32/good.py": "import drive\nfrom protocol import schema\nimport machine\n",
        "sim/hw/good.py": "import lift_imu_board\nimport bno086\nimport struct\n",
        "pi/good.py": "import numpy\nfrom protocol import datagram\nfrom pi import ekf\n",
    }  # fmt: skip
    for rel, text in ok.items():
        (root / rel).write_text(text)
    assert set(check(root)) == before
