#!/usr/bin/env python3
"""Lists functions under src/ longer than a limit (default 150 lines), longest first.

A function runs from its `fn` line to the line where its braces close; brace counting skips
string and char literals and comments well enough for this crate's code. Exits 1 when any
function is over the limit.
"""
import os
import re
import sys

ROOT = os.path.join(os.path.dirname(os.path.abspath(__file__)), "..", "src")
FN = re.compile(r"^\s*(pub(\([^)]*\))?\s+)?(const\s+)?(async\s+)?(unsafe\s+)?fn\s+(\w+)")


def strip(line):
    line = re.sub(r'"(\\.|[^"\\])*"', '""', line)
    line = re.sub(r"'(\\.|[^'\\])'", "''", line)
    return line.split("//")[0]


def main():
    limit = int(sys.argv[1]) if len(sys.argv) > 1 else 150
    found = []
    for dirpath, _, names in os.walk(ROOT):
        for name in names:
            if not name.endswith(".rs"):
                continue
            path = os.path.join(dirpath, name)
            lines = open(path, encoding="utf-8").read().split("\n")
            i = 0
            while i < len(lines):
                m = FN.match(lines[i])
                if not m:
                    i += 1
                    continue
                depth, started, j = 0, False, i
                while j < len(lines):
                    code = strip(lines[j])
                    if not started and code.rstrip().endswith(";") and "{" not in code:
                        break  # a declaration without a body
                    depth += code.count("{") - code.count("}")
                    started = started or "{" in code
                    if started and depth <= 0:
                        break
                    j += 1
                length = j - i + 1
                if started and length > limit:
                    found.append((length, os.path.relpath(path, ROOT + "/.."), i + 1, m.group(6)))
                i += 1
    for length, path, line, name in sorted(found, reverse=True):
        print(f"{length:5} {path}:{line} {name}")
    print(f"{len(found)} functions over {limit} lines")
    return 1 if found else 0


if __name__ == "__main__":
    sys.exit(main())
