"""Does every package of the Pi's install set have a wheel for the Raspberry Pi? (host)

    python -m tools.pi_wheels [--lock requirements-pi.lock] [--record FILE] [--write]

Asks the package index (pip download --only-binary=:all: for linux aarch64, CPython 3.11: Raspberry
Pi OS bookworm, glibc 2.36) for each pinned package of the lock file, then checks each wheel's tags:
pure Python (py3-none-any) or cp311 / abi3 for a manylinux/linux aarch64 platform no newer than
glibc 2.36. Prints the wheels with their download and installed sizes. --write records the answer
in the record file (tests/test_install_sets.py checks the lock against it offline); without it the
live answer is compared with the record. Exit 0: all good; 1: a package has no usable wheel or the
record is out of date; 2: bad input or pip failed.
"""

import argparse
import hashlib
import json
import os
import re
import subprocess
import sys
import tempfile
import zipfile

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
LOCK = os.path.join(ROOT, "requirements-pi.lock")
RECORD = os.path.join(ROOT, "tests", "data", "pi_wheels_aarch64.json")
PYTHON = (3, 11)  # Raspberry Pi OS bookworm
GLIBC = (2, 36)  # bookworm's glibc: manylinux_2_X with X <= 36 installs
INDEX = "https://pypi.org/simple"


def read_lock(path):
    """[(name, version)] of the 'name==version' lines of a lock file (comments skipped)."""
    pins = []
    with open(path) as f:
        for n, line in enumerate(f, 1):
            line = line.split("#", 1)[0].strip()
            if not line:
                continue
            m = re.fullmatch(r"([A-Za-z0-9_.\-]+)==([A-Za-z0-9_.+\-]+)", line)
            if not m:
                raise ValueError("%s:%d: not a 'name==version' pin: %r" % (path, n, line))
            pins.append((m.group(1), m.group(2)))
    return pins


def canonical(name):
    """PEP 503 normalised project name."""
    return re.sub(r"[-_.]+", "-", name).lower()


def wheel_tags(filename):
    """(name, version, [python tags], [abi tags], [platform tags]) of a wheel file name."""
    if not filename.endswith(".whl"):
        raise ValueError("not a wheel: %s" % filename)
    parts = filename[:-4].split("-")
    if len(parts) not in (5, 6):
        raise ValueError("not a wheel name: %s" % filename)
    name, version = parts[0], parts[1]
    py, abi, plat = parts[-3], parts[-2], parts[-1]
    return name, version, py.split("."), abi.split("."), plat.split(".")


def _platform_ok(tag):
    if tag == "any" or tag == "linux_aarch64":
        return True
    if tag == "manylinux2014_aarch64":
        return GLIBC >= (2, 17)
    m = re.fullmatch(r"manylinux_(\d+)_(\d+)_aarch64", tag)
    return bool(m) and (int(m.group(1)), int(m.group(2))) <= GLIBC


def _python_ok(py, abi):
    cp = "cp%d%d" % PYTHON
    if "none" in abi and any(p in ("py3", "py%d%d" % PYTHON, cp) for p in py):
        return True  # pure Python (or a C-free py3 wheel)
    if cp in py and cp in abi:
        return True
    # abi3 wheels built for an older CPython 3 work on 3.11.
    return "abi3" in abi and any(
        re.fullmatch(r"cp3(\d+)", p) and int(p[3:]) <= PYTHON[1] for p in py
    )


def installs_on_pi(filename):
    """True if the wheel installs on linux aarch64 / CPython 3.11 / glibc 2.36."""
    _n, _v, py, abi, plat = wheel_tags(filename)
    return _python_ok(py, abi) and any(_platform_ok(p) for p in plat)


def check_record(pins, record):
    """Problems (strings) of a lock's pins against a recorded index answer; [] when all is well."""
    by_name = {canonical(w["name"]): w for w in record["wheels"]}
    problems = []
    for name, version in pins:
        w = by_name.get(canonical(name))
        if w is None:
            problems.append("%s==%s: not in the record (run python -m tools.pi_wheels --write)"
                            % (name, version))  # fmt: skip
        elif w["version"] != version:
            problems.append("%s: lock pins %s, the record holds %s (re-record)"
                            % (name, version, w["version"]))  # fmt: skip
        elif not installs_on_pi(w["file"]):
            problems.append("%s==%s: %s does not install on aarch64 / CPython 3.11"
                            % (name, version, w["file"]))  # fmt: skip
    return problems


def _platform_args():
    args = ["--platform", "manylinux2014_aarch64", "--platform", "linux_aarch64"]
    for minor in range(17, GLIBC[1] + 1):
        args += ["--platform", "manylinux_2_%d_aarch64" % minor]
    return args


def ask_index(pins, index=INDEX):
    """Download each pin's aarch64 wheel into a temporary folder; [wheel dict] or RuntimeError."""
    wheels = []
    with tempfile.TemporaryDirectory(prefix="pi-wheels-") as d:
        for name, version in pins:
            cmd = [sys.executable, "-m", "pip", "download", "--disable-pip-version-check", "-q",
                   "--only-binary=:all:", "--no-deps", "--python-version", "%d.%d" % PYTHON,
                   "--implementation", "cp", "--abi", "cp%d%d" % PYTHON, "--index-url", index,
                   "-d", d] + _platform_args() + ["%s==%s" % (name, version)]  # fmt: skip
            before = set(os.listdir(d))
            r = subprocess.run(cmd, capture_output=True, text=True)
            new = sorted(set(os.listdir(d)) - before)
            if r.returncode != 0 or not new:
                err = [ln for ln in r.stderr.splitlines() if "ERROR" in ln] or r.stderr.splitlines()
                raise RuntimeError("%s==%s: no aarch64 / cp311 wheel (%s)"
                                   % (name, version, (err or ["pip failed"])[-1].strip()))  # fmt: skip
            path = os.path.join(d, new[0])
            with open(path, "rb") as f:
                digest = hashlib.sha256(f.read()).hexdigest()
            with zipfile.ZipFile(path) as z:
                installed = sum(i.file_size for i in z.infolist())
            wheels.append({"name": name, "version": version, "file": new[0], "sha256": digest,
                           "download_bytes": os.path.getsize(path),
                           "installed_bytes": installed})  # fmt: skip
    return wheels


def summary(wheels):
    """Table of the wheels and their total download and installed sizes."""
    lines = ["%-22s %-10s %10s %10s  %s" % ("package", "version", "download", "installed", "wheel")]
    for w in wheels:
        lines.append("%-22s %-10s %8.1f MB %8.1f MB  %s" % (
            w["name"], w["version"], w["download_bytes"] / 1e6, w["installed_bytes"] / 1e6,
            w["file"]))  # fmt: skip
    lines.append("%d packages, %.1f MB download, %.1f MB installed (plus the project itself)" % (
        len(wheels), sum(w["download_bytes"] for w in wheels) / 1e6,
        sum(w["installed_bytes"] for w in wheels) / 1e6))  # fmt: skip
    return "\n".join(lines)


def main(argv=None):
    ap = argparse.ArgumentParser(
        prog="python -m tools.pi_wheels",
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    ap.add_argument("--lock", default=LOCK, help="lock file to check (default: %(default)s)")
    ap.add_argument("--record", default=RECORD, help="recorded index answer (default: %(default)s)")
    ap.add_argument("--index", default=INDEX, help="package index (default: %(default)s)")
    ap.add_argument(
        "--write", action="store_true", help="record the live answer (default: compare)"
    )
    args = ap.parse_args(argv)
    try:
        pins = read_lock(args.lock)
    except (OSError, ValueError) as e:
        print("pi_wheels: error: %s" % e, file=sys.stderr)
        return 2
    try:
        wheels = ask_index(pins, args.index)
    except RuntimeError as e:
        print("pi_wheels: %s" % e, file=sys.stderr)
        return 1
    print(summary(wheels))
    bad = [w["file"] for w in wheels if not installs_on_pi(w["file"])]
    if bad:
        print("pi_wheels: these do not install on the Pi: %s" % ", ".join(bad), file=sys.stderr)
        return 1
    record = {"python": "%d.%d" % PYTHON, "glibc": "%d.%d" % GLIBC, "platform": "linux aarch64",
              "index": args.index, "lock": os.path.basename(args.lock), "wheels": wheels}  # fmt: skip
    if args.write:
        with open(args.record, "w") as f:
            json.dump(record, f, indent=1)
            f.write("\n")
        print("pi_wheels: recorded %s" % args.record)
        return 0
    try:
        with open(args.record) as f:
            old = json.load(f)
    except (OSError, ValueError) as e:
        print("pi_wheels: no usable record %s (%s); --write makes one" % (args.record, e))
        return 1
    if [(w["file"], w["sha256"]) for w in old["wheels"]] != [
        (w["file"], w["sha256"]) for w in wheels
    ]:
        print("pi_wheels: the index answer differs from %s: re-record with --write" % args.record)
        return 1
    print("pi_wheels: the index still answers as recorded in %s" % args.record)
    return 0


if __name__ == "__main__":
    sys.exit(main())
