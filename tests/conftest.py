"""Fixtures shared by the test files (CPython).

`realtime`: a test that runs the stack in real time (its parts racing the wall clock, as on the
robot) gets the CPU before the lockstep work of the other xdist workers while it runs.

`shipped_run(name)`: the shipped scenario `name` played whole in lockstep with its own seed, exactly
as `python -m sim eval` plays it. Each is played once per test session, whichever test file asks
first, and shared by every test that asks again, on every xdist worker (a file lock: a worker that
asks while another plays it waits for that run instead of playing it twice).
"""

import fcntl
import json
import os
import sys

import pytest


def pytest_configure(config):
    """Under `--dist loadgroup`, xdist deals the units out in the order of the collection below, not
    the largest file first (its default): the long shared runs start at once on every worker."""
    if hasattr(config.option, "loadscopereorder"):
        config.option.loadscopereorder = False


def _alone(item):
    """A slow test with no module-scoped fixture: a unit of its own under --dist loadgroup."""
    info = getattr(item, "_fixtureinfo", None)
    defs = info.name2fixturedefs.values() if info is not None else ()
    by_module = any(d[-1].scope == "module" for d in defs if d)
    return item.get_closest_marker("slow") is not None and not by_module


def _order(item):
    """0: slow tests that play or read a shared whole run (the 100 s matches first: their file
    sorts first), 1: other slow tests, 2: the rest (short units last fill the workers evenly)."""
    if item.get_closest_marker("slow") is None:
        return 2
    return 0 if "shipped_run" in getattr(item, "fixturenames", ()) else 1


def pytest_collection_modifyitems(config, items):
    """Which tests share a worker under `pytest -n N --dist loadgroup` (make test): a slow test with
    no module-scoped fixture is a unit of its own (the long scenario runs spread over the workers);
    every other test stays with its file (a module fixture is then built once). Long runs first; a
    file's other tests stay together (in one process too, its module fixtures are built once). The
    realtime tests share one unit."""
    alone = {id(item): _alone(item) for item in items}
    first = {}  # a file's tests that stay together go where the most urgent of them goes
    for item in items:
        if not alone[id(item)]:
            k = item.module.__name__
            first[k] = min(first.get(k, 2), _order(item))
    items.sort(key=lambda it: _order(it) if alone[id(it)] else first[it.module.__name__])
    for item in items:
        it = item.nodeid if alone[id(item)] else item.module.__name__
        if "realtime" in getattr(item, "fixturenames", ()):
            it = "realtime"  # one worker, one at a time: none lowers another's stack
        item.add_marker(pytest.mark.xdist_group(it))


def _tree(root_pid, skip_pid):
    """Pids of root_pid's descendants, without skip_pid and its own descendants (Linux /proc)."""
    kids = {}
    for d in os.listdir("/proc"):
        if d.isdigit():
            try:
                with open("/proc/%s/stat" % d) as f:
                    ppid = int(f.read().rpartition(")")[2].split()[1])
            except (OSError, ValueError, IndexError):
                continue  # gone meanwhile
            kids.setdefault(ppid, []).append(int(d))
    out, todo = [], list(kids.get(root_pid, ()))
    while todo:
        pid = todo.pop()
        if pid != skip_pid:
            out.append(pid)
            todo += kids.get(pid, ())
    return out


REALTIME_NICE = 19  # the other workers' threads while a realtime test runs: leftover CPU only


@pytest.fixture
def realtime():
    """The other xdist workers (and their children, each thread) at niceness 19 while the test
    runs, back to what they were after (where the system lets a process lower a niceness again:
    as root; else they stay low for the rest of the session, which costs only their order)."""
    if not os.environ.get("PYTEST_XDIST_WORKER") or not sys.platform.startswith("linux"):
        yield
        return
    old = {}
    for pid in _tree(os.getppid(), os.getpid()):
        try:
            tids = [int(t) for t in os.listdir("/proc/%d/task" % pid)]
        except OSError:
            continue
        for tid in tids:
            try:
                old[tid] = os.getpriority(os.PRIO_PROCESS, tid)
                os.setpriority(os.PRIO_PROCESS, tid, max(old[tid], REALTIME_NICE))
            except OSError:
                old.pop(tid, None)  # ended meanwhile, or not ours
    try:
        yield
    finally:
        for tid, nice in old.items():
            try:
                os.setpriority(os.PRIO_PROCESS, tid, nice)
            except OSError:
                pass  # ended, or no right to lower it again


def _shared_dir(tmp_path_factory):
    base = tmp_path_factory.getbasetemp()
    if os.environ.get("PYTEST_XDIST_WORKER"):
        base = base.parent  # the session's directory, above each worker's own
    d = base / "shipped_runs"
    d.mkdir(exist_ok=True)
    return d


@pytest.fixture(scope="session")
def shipped_run(tmp_path_factory):
    from sim import scenario
    from sim.run import run_one

    root = _shared_dir(tmp_path_factory)
    mine = {}

    def get(name):
        if name in mine:
            return mine[name]
        done = root / (name + ".json")
        with open(root / (name + ".lock"), "w") as lock:
            fcntl.flock(lock, fcntl.LOCK_EX)  # held while this worker plays it
            if not done.exists():
                r = run_one(scenario.load(name), "lockstep", str(root / name), progress=None)
                tmp = root / (name + ".json.part")
                tmp.write_text(json.dumps(r, default=float))
                os.replace(tmp, done)
        mine[name] = json.loads(done.read_text())
        return mine[name]

    return get
