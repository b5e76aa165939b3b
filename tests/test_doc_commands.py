"""Every command block of README.md and docs/ runs as written, or is marked as needing the robot
and checked against its --help (host). The markers: tests/doc_commands.py."""

import os
import re
import select
import signal
import subprocess
import sys
import time

import pytest

from tests import doc_commands as dc

ROOT = dc.ROOT
BLOCKS, PROBLEMS = dc.all_blocks()
VENV_BIN = os.path.join(ROOT, ".venv", "bin")
HELP_CACHE = {}


def test_every_command_block_is_marked_and_in_a_fence():
    assert PROBLEMS == [], "\n".join(PROBLEMS)


def test_the_marker_parser_sees_commands_markers_and_mistakes(tmp_path):
    doc = tmp_path / "x.md"
    doc.write_text(
        "<!-- doc-test: run files=a.png:tests/x.png timeout=5 -->\n```sh\n"
        "python -m sim list   # the scenarios\nmake \\\n  test\npython - <<'EOF'\nprint(1)\nEOF\n```\n\n"
        "```sh\nmake demo\n```\n\n<!-- doc-test: maybe -->\n```sh\nls\n```\n\n"
        "Text:\n\n    python -m pi.client status\n"
    )
    found, problems = dc.blocks(str(doc))
    assert found[0].kind == "run" and found[0].keys == {
        "files": "a.png:tests/x.png",
        "timeout": "5",
    }
    assert found[0].commands() == ["python -m sim list", "make test",
                                   "python - <<'EOF'\nprint(1)\nEOF"]  # fmt: skip
    assert len(problems) == 3, problems
    assert (
        "without a <!-- doc-test" in problems[0] and "unknown doc-test kind 'maybe'" in problems[1]
    )
    assert "indented block" in problems[2]
    assert dc.help_target(".venv/bin/python -m pi.client --port 5 goto 1 2 3 [--wait]") == (
        "pi.client", "goto", ["--port", "--wait"])  # fmt: skip


def _env(extra=None):
    env = dict(os.environ, PYTHONPATH=ROOT, PATH=VENV_BIN + os.pathsep + os.environ["PATH"])
    env.pop("HOLONOMIC_API", None)
    env.update(extra or {})
    return env


def workdir(tmp, block):
    """A working directory that looks like the repository's root (every top-level entry linked,
    out/ its own) with the block's files= linked in."""
    os.makedirs(tmp, exist_ok=True)
    for name in os.listdir(ROOT):
        if name in ("out", ".git") or os.path.exists(os.path.join(tmp, name)):
            continue
        os.symlink(os.path.join(ROOT, name), os.path.join(tmp, name))
    for pair in filter(None, block.keys.get("files", "").split(",")):
        name, src = pair.split(":", 1)
        dst = os.path.join(tmp, name)
        os.makedirs(os.path.dirname(dst), exist_ok=True)
        if not os.path.exists(dst):
            os.symlink(os.path.join(ROOT, src), dst)
    return tmp


def run_shell(cmd, cwd, env, timeout):
    """(exit code, output) of one shell command; a timeout fails."""
    p = subprocess.run(["bash", "-c", cmd], cwd=cwd, env=env, capture_output=True, text=True,
                       timeout=timeout, stdin=subprocess.DEVNULL)  # fmt: skip
    return p.returncode, p.stdout + p.stderr


def _help(argv):
    """(exit code, output) of `python -m MODULE ... --help`, run in this process (the modules are
    imported once for all the checks): argparse prints the help and exits."""
    import contextlib
    import io
    import runpy
    import warnings

    buf = io.StringIO()
    old = sys.argv
    sys.argv = [argv[0]] + argv[1:]
    try:
        with (
            contextlib.redirect_stdout(buf),
            contextlib.redirect_stderr(buf),
            warnings.catch_warnings(),
        ):
            warnings.simplefilter(
                "ignore", RuntimeWarning
            )  # "found in sys.modules": imported before
            runpy.run_module(argv[0], run_name="__main__", alter_sys=False)
        code = 0
    except SystemExit as e:
        code = e.code if isinstance(e.code, int) else (0 if e.code is None else 1)
    except Exception as e:  # noqa: BLE001 - a module that fails to start: the check reports it
        code, buf = 1, io.StringIO("%s: %s" % (type(e).__name__, e))
    finally:
        sys.argv = old
    return code, buf.getvalue()


def check_help(cmd, cwd, env):
    """Problems with a command that is not run: its module's --help (and its subcommand's) must
    work and name every option the line uses; a make target must exist."""
    words = cmd.split()
    if words[:1] == ["sudo"]:
        words = words[1:]
    if words[:1] == ["make"]:
        target = next((w for w in words[1:] if "=" not in w and not w.startswith("-")), "")
        code, out = run_shell("make -n %s" % target, cwd, env, 60)
        return [] if code == 0 else ["`make -n %s` failed: %s" % (target, out.strip()[-300:])]
    ht = dc.help_target(cmd)
    if ht is None:
        return []  # a shell command of the Pi (apt, git, systemctl, ...): not ours to check
    mod, sub, opts = ht
    texts = []
    for argv in ([mod, "--help"], [mod, sub, "--help"] if sub else None):
        if argv is None:
            continue
        key = tuple(argv)
        if key not in HELP_CACHE:
            HELP_CACHE[key] = _help(argv)
        code, out = HELP_CACHE[key]
        if argv[-2] == mod and code != 0:
            return ["`python -m %s --help` failed (exit %d): %s" % (mod, code, out[-300:])]
        if code == 0:
            texts.append(out)
    missing = [o for o in opts if not any(o in t for t in texts)]
    return ["`%s`: %s not in its --help" % (cmd, ", ".join(missing))] if missing else []


def _blocks(*kinds):
    return [pytest.param(b, id=b.where) for b in BLOCKS if b.kind in kinds]


def test_the_help_check_finds_an_option_that_is_not_there(tmp_path):
    cwd, env = str(tmp_path), _env()
    assert check_help("python -m pi.client goto 1 2 3 --wait --v-max 300", cwd, env) == []
    assert "--nonsense" in check_help("python -m pi.client goto 1 2 3 --nonsense", cwd, env)[0]
    assert "failed" in check_help("python -m pi.no_such_module --x", cwd, env)[0]
    assert "make -n no-such-target" in check_help("make no-such-target", ROOT, env)[0]
    assert check_help("sudo systemctl restart holonomic-loc", cwd, env) == []


@pytest.mark.parametrize(
    "doc", [pytest.param(p, id=os.path.relpath(p, ROOT)) for p in dc.doc_files()]
)
def test_commands_named_in_the_text_match_their_help(doc, tmp_path):
    """Every `python -m MODULE ...` code span of the prose: the module runs --help and knows every
    option the span names."""
    problems = ["%s:%d: %s" % (os.path.relpath(doc, ROOT), n, p)
                for n, c in dc.inline_commands(doc) for p in check_help(c, ROOT, _env())]  # fmt: skip
    assert problems == [], "\n".join(problems)


@pytest.mark.parametrize("block", _blocks("hardware", "synopsis"))
def test_commands_that_need_the_robot_match_their_help(block, tmp_path):
    cwd, env = workdir(str(tmp_path), block), _env()
    problems = [p for c in block.commands() for p in check_help(c, cwd, env)]
    assert problems == [], "%s:\n%s" % (block.where, "\n".join(problems))


def _run_block(block, cwd, env):
    timeout = float(block.keys.get("timeout", 120))
    if block.lang == "python":
        code, out = run_shell("python - <<'EOF'\n%s\nEOF" % block.text, cwd, env, timeout)
        assert code == 0, "%s: the python block failed (exit %d):\n%s" % (block.where, code, out)
        return
    # One shell, so that a variable set on one line is seen on the next (as a reader's terminal).
    script = "set -e\n" + "\n".join(block.commands())
    code, out = run_shell(script, cwd, env, timeout * max(1, len(block.commands())))
    assert code == 0, "%s failed (exit %d):\n%s\n---\n%s" % (block.where, code, script, out[-3000:])
    assert "Traceback" not in out, "%s:\n%s" % (block.where, out[-3000:])


@pytest.mark.slow
def test_runnable_blocks_run_as_written(tmp_path):
    """Every `run` block in the docs' order, in one working directory (a later block may read what
    an earlier one wrote, as a reader following the page does)."""
    blocks = [b for b in BLOCKS if b.kind == "run"]
    assert blocks, "no run block in the docs"
    cwd = str(tmp_path / "root")
    for b in blocks:
        _run_block(b, workdir(cwd, b), _env())


@pytest.mark.slow
def test_long_commands_start_without_an_error(tmp_path):
    """The first command of each `start` block runs for its timeout (all at once) without an
    error, or ends with exit 0 before; the block's other commands are checked against --help."""
    started, problems, rest = [], [], []
    for k, block in enumerate(b for b in BLOCKS if b.kind == "start"):
        cwd = workdir(str(tmp_path / str(k)), block)
        cmds = block.commands()
        rest += [(c, cwd) for c in cmds[1:]]
        p = subprocess.Popen(["bash", "-c", cmds[0]], cwd=cwd, env=_env(), text=True,
                             stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                             stdin=subprocess.DEVNULL, start_new_session=True)  # fmt: skip
        started.append((block, cmds[0], p, time.monotonic() + float(block.keys.get("timeout", 12))))
    for c, cwd in rest:  # while the long ones run
        problems += check_help(c, cwd, _env())
    for block, cmd, p, t_end in started:
        try:
            out, _ = p.communicate(timeout=max(0.1, t_end - time.monotonic()))
            if p.returncode != 0:
                problems.append("%s: `%s` ended with exit %d:\n%s"
                                % (block.where, cmd, p.returncode, out[-1500:]))  # fmt: skip
        except subprocess.TimeoutExpired:
            os.killpg(p.pid, signal.SIGTERM)
            try:
                out, _ = p.communicate(timeout=20)
            except subprocess.TimeoutExpired:
                os.killpg(p.pid, signal.SIGKILL)
                out, _ = p.communicate()
            bad = [w for w in ("Traceback", "error:", "usage:") if w in out]
            if bad:
                problems.append("%s: `%s` printed %s:\n%s" % (block.where, cmd, bad, out[-1500:]))
    assert problems == [], "\n".join(problems)


class Sandbox:
    """`python -m sim sandbox` in a working directory, its output read in the background."""

    def __init__(self, cwd):
        self.cwd = cwd
        self.p = subprocess.Popen([sys.executable, "-m", "sim", "sandbox", "--api-port", "0",
                                   "--status-s", "0"], cwd=cwd, env=_env(), text=True,
                                  stdin=subprocess.PIPE, stdout=subprocess.PIPE,
                                  stderr=subprocess.STDOUT, bufsize=1,
                                  start_new_session=True)  # fmt: skip
        self.out = []
        line = self.wait_for(r"robot API\s+127\.0\.0\.1:(\d+)", 120)
        self.port = int(re.search(r"127\.0\.0\.1:(\d+)", line).group(1))
        self.wait_for(r"Ctrl-C to end", 10)

    def wait_for(self, pattern, timeout):
        t_end = time.monotonic() + timeout
        while time.monotonic() < t_end:
            r, _, _ = select.select([self.p.stdout], [], [], 0.2)
            if r:
                line = self.p.stdout.readline()
                if not line:
                    break
                self.out.append(line)
                if re.search(pattern, line):
                    return line
        raise AssertionError("sandbox: no %r in:\n%s" % (pattern, "".join(self.out)))

    def say(self, word, expect):
        self.p.stdin.write(word + "\n")
        self.p.stdin.flush()
        return self.wait_for(expect, 30)

    def close(self):
        """Ctrl-C as a terminal sends it, to the whole process group; (exit code, all output)."""
        try:
            os.killpg(self.p.pid, signal.SIGINT)
            rest, _ = self.p.communicate(timeout=40)
            self.out.append(rest)
        except (OSError, subprocess.TimeoutExpired):
            # Still running 40 s after Ctrl-C: say which parts did not end (then end them).
            left = subprocess.run(
                ["ps", "-o", "pid,stat,wchan:24,args", "--no-headers", "-g", str(self.p.pid)],
                capture_output=True,
                text=True,
            ).stdout
            os.killpg(self.p.pid, signal.SIGKILL)
            self.out.append(self.p.communicate()[0] or "")  # what it printed meanwhile
            self.out.append("\n[the test: still running 40 s after Ctrl-C:\n%s]" % left)
        return self.p.returncode, "".join(self.out)


@pytest.mark.slow
def test_sandbox_blocks_run_against_a_sandbox(tmp_path, realtime):
    """One sandbox for every `sandbox` block (bring-up's first steps, the robot program of
    motion.md): the supervisor stopped for the ones that speak to a board themselves."""
    blocks = [b for b in BLOCKS if b.kind == "sandbox"]
    assert blocks, "no sandbox block in the docs"
    cwd = workdir(str(tmp_path / "root"), blocks[0])
    box = Sandbox(cwd)
    try:
        env = _env({"HOLONOMIC_API": "127.0.0.1:%d" % box.port})
        for b in blocks:
            workdir(cwd, b)
            if b.keys.get("stop-supervisor") == "1":
                box.say("stop", "supervisor stopped")
            try:
                _run_block(b, cwd, env)
            finally:
                if b.keys.get("stop-supervisor") == "1":
                    box.say("start", "supervisor started")
    finally:
        code, out = box.close()
    assert code == 0 and "sandbox: ending" in out, out
    assert "Traceback" not in out, out  # Ctrl-C ends every part in order, none with a traceback
