"""Settings tables in docs/*.md, generated from the settings definitions (host).

A doc holds a block per table, between these two lines, and this tool rewrites what is inside:

    <!-- settings pi/settings.py:FILTER -->
    <!-- end settings -->

python -m tools.settings_doc           rewrite every block in docs/*.md and README.md
python -m tools.settings_doc --check   exit 1 naming each block that differs from the code
"""

import argparse
import importlib.util
import pathlib
import re
import sys

ROOT = pathlib.Path(__file__).resolve().parent.parent
DOCS = sorted((ROOT / "docs").glob("*.md")) + [ROOT / "README.md"]
BLOCK = re.compile(r"(<!-- settings ([\w/.\-]+):(\w+) -->\n)(.*?)(<!-- end settings -->)", re.S)

# Every settings table of the project; each must appear in some doc (tests check it).
TABLES = (
    ("firmware/chassis_esp32/chassis_settings.py", "TABLE"),
    ("firmware/lift_imu_esp32/lift_settings.py", "TABLE"),
    ("pi/settings.py", "FILTER"),
    ("pi/settings.py", "THESIS"),
    ("pi/settings.py", "UKF"),
    ("pi/settings.py", "PF"),
    ("pi/settings.py", "SUPERVISOR"),
    ("pi/settings.py", "MOTION"),
)


def load_table(path, name):
    """The settings tuple `name` of the module at `path` (relative to the repository root)."""
    full = ROOT / path
    if not full.is_file():
        raise SystemExit("settings_doc: %s does not exist" % path)
    if str(ROOT) not in sys.path:
        sys.path.insert(0, str(ROOT))
    spec = importlib.util.spec_from_file_location("_settings_doc_" + full.stem, full)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    if not hasattr(mod, name):
        raise SystemExit("settings_doc: %s has no table %s" % (path, name))
    return getattr(mod, name)


def _cell(value):
    text = repr(value) if isinstance(value, str) else str(value)
    return text.replace("|", "\\|")


def render(table):
    """Markdown table of a settings tuple: setting, default, range, unit, meaning."""
    lines = ["| setting | default | range | unit | meaning |", "|---|---|---|---|---|"]
    for name, default, lo, hi, unit, doc in table:
        rng = "" if lo is None else "%s to %s" % (lo, hi)
        lines.append(
            "| `%s` | `%s` | %s | %s | %s |" % (name, _cell(default), rng, unit, _cell(doc))
        )
    return "\n".join(lines) + "\n"


def rewrite(text):
    """(new text, [(path, table) of each block]) with every block regenerated."""
    found = []

    def sub(m):
        found.append((m.group(2), m.group(3)))
        return m.group(1) + render(load_table(m.group(2), m.group(3))) + m.group(5)

    return BLOCK.sub(sub, text), found


def _name(path):
    try:
        return str(path.relative_to(ROOT))
    except ValueError:
        return str(path)


def run(check, docs=DOCS):
    """Rewrite (or with check, compare) every block; returns the list of problems."""
    problems, seen = [], set()
    for doc in docs:
        if not doc.is_file():
            continue
        old = doc.read_text()
        new, found = rewrite(old)
        seen.update(found)
        if new != old:
            if check:
                problems.append("%s: settings tables differ from the code" % _name(doc))
            else:
                doc.write_text(new)
                print("rewrote %s" % _name(doc))
    for path, name in TABLES:
        if (path, name) not in seen:
            problems.append("no doc has a block for %s:%s" % (path, name))
    return problems


def main(argv=None):
    ap = argparse.ArgumentParser(
        prog="python -m tools.settings_doc",
        description="Regenerate (or check) the settings tables in docs/*.md from the code.",
    )
    ap.add_argument(
        "--check", action="store_true", help="only compare; exit 1 if a table is out of date"
    )
    args = ap.parse_args(argv)
    problems = run(args.check)
    for p in problems:
        print(p, file=sys.stderr)
    if problems and args.check:
        print("run: python -m tools.settings_doc", file=sys.stderr)
    return 1 if problems else 0


if __name__ == "__main__":
    sys.exit(main())
