"""The dependency rules, checked on the real tree and shown to catch planted bad files (CPython).

Board modules (protocol/, portable/, firmware/*) run on MicroPython: they import only what it has,
their own package or board directory, never sim/ (not even the MicroPython emulators in sim/hw,
which are test doubles, not board code) and nothing host-side. sim/hw itself must stay
MicroPython-compatible. The host packages pi/ and vision_server/ never import sim, bench or tools;
sim/ never imports bench or tools. No module imports itself around a loop (lazy imports inside
functions count: a loop is a loop wherever its import statement sits).
"""

import ast
import pathlib
import posixpath

import pytest

ROOT = pathlib.Path(__file__).resolve().parent.parent
SHARED_DIRS = ("protocol", "portable")  # packages shared by the boards and the host
BOARD_DIRS = ("firmware/chassis_esp32", "firmware/lift_imu_esp32")  # flat on each board
EMULATOR_DIRS = ("sim/hw",)  # MicroPython stand-ins for the boards' hardware (flat)
HOST_DIRS = ("pi", "vision_server")
HOST_FORBIDDEN = {"sim", "bench", "tools", "tests"}
SIM_DIRS = ("sim",)
SIM_FORBIDDEN = {"bench", "tools", "tests"}
GRAPH_DIRS = ("protocol", "portable", "pi", "vision_server", "sim", "bench", "tools")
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


def read_tree(root):
    """{posix path under root: parsed module} for every .py file the rules look at."""
    root = pathlib.Path(root)
    out = {}
    dirs = dict.fromkeys(SHARED_DIRS + BOARD_DIRS + EMULATOR_DIRS + HOST_DIRS + GRAPH_DIRS)
    for d in dirs:
        for path in sorted((root / d).rglob("*.py")):
            rel = path.relative_to(root).as_posix()
            out[rel] = ast.parse(path.read_text(), rel)
    return out


_IMPORT_NODES = {}  # id(module) -> its import statements (the tree's modules live as long as TREE)


def _import_nodes(module):
    key = id(module)
    if key not in _IMPORT_NODES:
        _IMPORT_NODES[key] = (module, [n for n in ast.walk(module)
                                       if isinstance(n, (ast.Import, ast.ImportFrom))])  # fmt: skip
    return _IMPORT_NODES[key][1]


def _imports(tree):
    for node in _import_nodes(tree):
        if isinstance(node, ast.Import):
            for a in node.names:
                yield node.lineno, a.name
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                yield node.lineno, "." * node.level + (node.module or "")
            else:
                yield node.lineno, node.module


def _under(tree, d, deep=True):
    """The (path, module) pairs of the tree in folder d (and below it if deep), sorted."""
    pre = d + "/"
    return [(rel, tree[rel]) for rel in sorted(tree)
            if rel.startswith(pre) and (deep or "/" not in rel[len(pre):])]  # fmt: skip


def _stems(tree, dirs):
    return {posixpath.basename(rel)[:-3] for d in dirs for rel, _ in _under(tree, d, deep=False)}


_SYNTAX = {}


def _syntax_problems(module, where):
    """Things that parse on CPython but fail on the unix port (field notes)."""
    key = (id(module), where)
    if key not in _SYNTAX:
        _SYNTAX[key] = (module, _find_syntax_problems(module, where))
    return _SYNTAX[key][1]


def _find_syntax_problems(module, where):
    bad = []
    for node in ast.walk(module):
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


def check(tree):
    """Every violation of the dependency rules in tree (read_tree's), one 'file:line what' each."""
    board = _stems(tree, BOARD_DIRS)
    emulators = _stems(tree, EMULATOR_DIRS)
    bad = []

    def micropython_file(where, module, allowed):
        for line, name in _imports(module):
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
        bad.extend(_syntax_problems(module, where))

    def forbidden(dirs, names, what):
        for d in dirs:
            for where, module in _under(tree, d):
                for line, name in _imports(module):
                    if name.split(".")[0] in names:
                        bad.append("%s:%d %s imports %s" % (where, line, what, name))

    for d in SHARED_DIRS:
        for where, module in _under(tree, d):
            micropython_file(where, module, MICROPYTHON_MODULES | SHARED)  # never board or sim
    for d in BOARD_DIRS:
        own = _stems(tree, (d,))
        for where, module in _under(tree, d, deep=False):
            micropython_file(where, module, MICROPYTHON_MODULES | SHARED | own)
    for d in EMULATOR_DIRS:
        for where, module in _under(tree, d, deep=False):
            micropython_file(where, module, MICROPYTHON_MODULES | SHARED | board | emulators)
    forbidden(HOST_DIRS, HOST_FORBIDDEN, "host package")
    forbidden(SIM_DIRS, SIM_FORBIDDEN, "the simulator")
    bad.extend(import_loops(tree))
    return bad


def _module_graph(tree):
    """{module: {(line, module it imports)}} over GRAPH_DIRS, imports resolved to the tree's modules."""
    files = {}
    for d in GRAPH_DIRS:
        for rel, module in _under(tree, d):
            parts = rel[:-3].split("/")
            if parts[-1] == "__init__":
                parts.pop()
            files[".".join(parts)] = (rel, module)

    def resolve(name):
        while name and name not in files:
            name = name.rpartition(".")[0]
        return name

    graph = {}
    for mod, (rel, module) in files.items():
        is_pkg = rel.endswith("/__init__.py")
        package = mod.split(".") if is_pkg else mod.split(".")[:-1]
        edges = graph.setdefault(mod, set())
        for node in _import_nodes(module):
            if isinstance(node, ast.Import):
                targets = [a.name for a in node.names]
            elif isinstance(node, ast.ImportFrom):
                base = node.module or ""
                if node.level:
                    up = package[: len(package) - (node.level - 1)]
                    base = ".".join(up + ([base] if base else []))
                targets = [base + "." + a.name if base else a.name for a in node.names]
            else:
                continue
            for t in targets:
                hit = resolve(t)
                # a module importing its own package's __init__ is not a loop worth naming
                if hit and hit != mod and not mod.startswith(hit + "."):
                    edges.add((node.lineno, hit))
    return graph, {m: rel for m, (rel, _) in files.items()}


def import_loops(tree):
    """One 'file:line module imports X, which leads back to it' string per loop (strongly
    connected component of the import graph), named at its first module's import."""
    graph, files = _module_graph(tree)
    index, low, stack, on, loops = {}, {}, [], set(), []

    def visit(v):  # Tarjan's strongly connected components, iterative
        work = [(v, iter(sorted(graph[v])))]
        index[v] = low[v] = len(index)
        stack.append(v)
        on.add(v)
        while work:
            node, it = work[-1]
            for _line, w in it:
                if w not in index:
                    index[w] = low[w] = len(index)
                    stack.append(w)
                    on.add(w)
                    work.append((w, iter(sorted(graph[w]))))
                    break
                if w in on:
                    low[node] = min(low[node], index[w])
            else:
                work.pop()
                if work:
                    low[work[-1][0]] = min(low[work[-1][0]], low[node])
                if low[node] == index[node]:
                    comp = []
                    while True:
                        w = stack.pop()
                        on.discard(w)
                        comp.append(w)
                        if w == node:
                            break
                    if len(comp) > 1:
                        loops.append(sorted(comp))

    for v in sorted(graph):
        if v not in index:
            visit(v)
    bad = []
    for comp in loops:
        first = comp[0]
        line, to = min((ln, w) for ln, w in graph[first] if w in comp)
        where = files[first]
        bad.append("%s:%d import loop: %s imports %s, which leads back to it (%s)"
                   % (where, line, first, to, " <-> ".join(comp)))  # fmt: skip
    return bad


TREE = read_tree(ROOT)
BEFORE = None


def _planted(files):
    """The violations that files {path: text} add to the real tree."""
    global BEFORE
    if BEFORE is None:
        BEFORE = set(check(TREE))
    tree = dict(TREE)
    tree.update({rel: ast.parse(text, rel) for rel, text in files.items()})
    return [b for b in check(tree) if b not in BEFORE]


def test_the_tree_follows_the_dependency_rules():
    bad = check(TREE)
    assert not bad, "\n".join(bad)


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
    "sim/bad_bench.py": ("from bench import filter_bench\n", "the simulator imports bench"),
}


LOOPS = {  # two new modules that import each other, one of them lazily: (file, text)
    "pi": (("pi/loop_a.py", "from pi import loop_b\n"),
           ("pi/loop_b.py", "def f():\n    from pi.loop_a import g\n")),
    "across packages": (("sim/loop_a.py", "import vision_server.loop_b\n"),
                        ("vision_server/loop_b.py", "from vision_server import loop_c\n"),
                        ("vision_server/loop_c.py", "from . import loop_b\nimport pi.loop_d\n"),
                        ("pi/loop_d.py", "")),
}  # fmt: skip


@pytest.mark.parametrize("kind", sorted(LOOPS))
def test_the_check_catches_a_planted_import_loop(kind):
    new = _planted(dict(LOOPS[kind]))
    assert len(new) == 1 and "import loop" in new[0], new
    assert "loop_d" not in new[0], new  # a module the loop only leads to is not in it


@pytest.mark.parametrize("rel", sorted(PLANTED))
def test_the_check_catches_a_planted_bad_file(rel):
    text, why = PLANTED[rel]
    new = _planted({rel: text})
    assert new and all(b.startswith(rel + ":") for b in new), new
    assert any(why in b for b in new), new


def test_the_check_accepts_what_the_rules_allow():
    ok = {
        "firmware/chassis_esp32/good.py": "import drive\nfrom protocol import schema\nimport machine\n",
        "sim/hw/good.py": "import lift_imu_board\nimport bno086\nimport struct\n",
        "pi/good.py": "import numpy\nfrom protocol import datagram\nfrom pi import ekf\n",
    }  # fmt: skip
    assert _planted(ok) == []
