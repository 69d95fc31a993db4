#!/usr/bin/env python3
"""Library files over a line budget and functions over a length budget.

    scripts/sizes.py [ROOT] [--file-max 800] [--fn-max 120]

Library code is every `*.rs` under a crate's `src/` (tests/, benches/, examples/ and
`fuzz/` are left out). A function's length runs from its `fn` line to its closing brace,
found by counting braces outside strings, chars and comments; a file's `#[cfg(test)] mod`
at its end counts towards the file's length only. Exits 1 when anything is over.
"""
import argparse
import pathlib
import re
import sys

FN = re.compile(r"^\s*(pub(\([^)]*\))?\s+)?(const\s+)?(async\s+)?(unsafe\s+)?(extern\s+\"C\"\s+)?fn\s+(\w+)")


def strip(line, state):
    """The line without strings, chars and comments; `state` carries block comments."""
    out, i, n = [], 0, len(line)
    while i < n:
        if state["block"]:
            j = line.find("*/", i)
            if j < 0:
                return "".join(out)
            state["block"], i = False, j + 2
            continue
        c = line[i]
        if line.startswith("//", i):
            break
        if line.startswith("/*", i):
            state["block"], i = True, i + 2
            continue
        if c == '"':
            i += 1
            while i < n and line[i] != '"':
                i += 2 if line[i] == "\\" else 1
            i += 1
            continue
        if c == "'" and i + 2 < n and (line[i + 2] == "'" or line[i + 1] == "\\"):
            j = line.find("'", i + 2)
            i = j + 1 if j > 0 else n
            continue
        out.append(c)
        i += 1
    return "".join(out)


def functions(lines):
    state = {"block": False}
    stack = []  # (name, start line, depth at start)
    depth = 0
    for no, raw in enumerate(lines, 1):
        m = FN.match(raw)
        code = strip(raw, state)
        if m and "{" in code:
            stack.append((m.group(7), no, depth))
        elif m and ";" not in code:
            stack.append((m.group(7), no, depth))
        for ch in code:
            if ch == "{":
                depth += 1
            elif ch == "}":
                depth -= 1
                while stack and depth == stack[-1][2] and stack[-1][1] <= no:
                    name, start, _ = stack.pop()
                    yield name, start, no - start + 1
        if m and ";" in code and "{" not in code and stack and stack[-1][1] == no:
            stack.pop()


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("root", nargs="?", default=".")
    ap.add_argument("--file-max", type=int, default=800)
    ap.add_argument("--fn-max", type=int, default=120)
    a = ap.parse_args()
    root = pathlib.Path(a.root)
    bad = 0
    for p in sorted(root.rglob("*.rs")):
        parts = p.relative_to(root).parts
        if "target" in parts[0] or "src" not in parts or "fuzz" in parts or parts[0].startswith("."):
            continue
        lines = p.read_text().splitlines()
        # Unit tests at the end of a file count towards its length, not as library functions.
        body = lines
        for i, line in enumerate(lines):
            if line.strip() == "#[cfg(test)]" and i + 1 < len(lines) and lines[i + 1].lstrip().startswith("mod "):
                body = lines[:i]
                break
        if len(lines) > a.file_max:
            print(f"{p}: {len(lines)} lines")
            bad += 1
        for name, start, length in functions(body):
            if length > a.fn_max:
                print(f"{p}:{start}: fn {name} is {length} lines")
                bad += 1
    sys.exit(1 if bad else 0)


if __name__ == "__main__":
    main()
