#!/usr/bin/env python3
"""Every source file is named in docs/ARCHITECTURE.md, under its own folder (issue 40).

ARCHITECTURE lists each source folder as a `### \\`DIR/\\`` section with one `- \\`file.rs\\` — …`
line per file. This fails, naming them, on a tracked `.rs` file under a listed crate's
`src/` that its folder's section does not name, on a section without a folder in the tree,
and on a named file that does not exist.

    python3 .ci/architecture-files.py
"""
import os
import re
import subprocess
import sys

ROOT = os.path.join(os.path.dirname(os.path.abspath(__file__)), "..")
DOC = "docs/ARCHITECTURE.md"


def main():
    text = open(os.path.join(ROOT, DOC), encoding="utf-8").read()
    sections = {}
    current = None
    for line in text.splitlines():
        m = re.match(r"^###\s+`([^`]+/)`\s*$", line)
        if m:
            current = m.group(1)
            sections.setdefault(current, set())
            continue
        if line.startswith("#"):
            current = None
            continue
        m = re.match(r"^- `([A-Za-z0-9_]+\.rs)`", line)
        if current and m:
            sections[current].add(m.group(1))
    tracked = subprocess.run(["git", "ls-files", "*.rs"], capture_output=True, text=True, cwd=ROOT, check=True)
    files = [f for f in tracked.stdout.split() if "/src/" in f]
    problems = []
    for folder, names in sorted(sections.items()):
        if not os.path.isdir(os.path.join(ROOT, folder)):
            problems.append(f"{DOC}: the section `{folder}` names a folder that does not exist")
            continue
        for name in sorted(names):
            if folder + name not in files:
                problems.append(f"{DOC}: `{folder}{name}` is named but not in the tree")
    for f in files:
        folder, name = f.rsplit("/", 1)
        folder += "/"
        if folder in sections and name not in sections[folder]:
            problems.append(f"{f}: not named in {DOC}'s section `{folder}`; add a line '- `{name}` — what it is.'")
        elif folder not in sections and any(f.startswith(s) for s in sections):
            problems.append(f"{f}: its folder `{folder}` has no section in {DOC}; add '### `{folder}`' with a line per file")
    if problems:
        print("\n".join(problems), file=sys.stderr)
        return 1
    print(f"architecture-files: {len(files)} source files under {len(sections)} folders, each named in {DOC}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
