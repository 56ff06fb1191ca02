#!/usr/bin/env python3
"""Lists import circles between the crate's source files (the `cargo modules`-style check).

Every `crate::a::b`, `super::` or `self::` path in a file's code (in `use` items and in
expressions; comments and `mod tests` left out) is an edge from that
file's module to the deepest module under `src/` that the path names. Child modules that
their parent declares (`mod x;`, `pub use`) do not count as edges from parent to child, so a
`mod.rs` that only declares and re-exports is not a circle with its children. Exits 1 and
prints each circle (a strongly connected component of more than one module) when any exists.
"""
import os
import re
import sys

ROOT = os.path.join(os.path.dirname(os.path.abspath(__file__)), "..", "src")


def module_of(path):
    rel = os.path.relpath(path, ROOT)[:-3]
    parts = rel.split(os.sep)
    if parts[-1] in ("mod", "lib", "main"):
        parts = parts[:-1]
    return tuple(parts)


def main():
    files = {}
    for dirpath, _, names in os.walk(ROOT):
        for name in names:
            if name.endswith(".rs"):
                p = os.path.join(dirpath, name)
                files[module_of(p)] = p
    modules = set(files)
    edges = {m: set() for m in modules}
    path_re = re.compile(r"\b(crate|super|self)((?:::[A-Za-z_][A-Za-z0-9_]*)+)")
    group_re = re.compile(r"use\s+(crate|super|self)::([A-Za-z0-9_:]*)\{([^;]*)\};", re.S)
    for mod, p in files.items():
        def absolute(root, segs):
            if root == "crate":
                return segs
            base = list(mod)
            if root == "super":
                base = base[:-1]
            while segs and segs[0] == "super":
                base = base[:-1]
                segs = segs[1:]
            return base + segs

        text = open(p, encoding="utf-8").read()
        # Tests inside a file may reach anywhere; they are not part of the layering.
        text = re.split(r"#\[cfg\(test\)\]\s*mod tests", text)[0]
        # Comments (doc links among them) name modules without using them.
        text = re.sub(r"//[^\n]*", "", text)
        targets = []
        for m in path_re.finditer(text):
            targets.append(absolute(m.group(1), m.group(2).strip(":").split("::")))
        for m in group_re.finditer(text):
            prefix = [s for s in m.group(2).split("::") if s]
            for item in re.split(r"[,\s]+", m.group(3)):
                item = item.strip("{} ")
                if item and item != "self":
                    targets.append(absolute(m.group(1), prefix + item.split("::")))
        for segs in targets:
            best = None
            for i in range(len(segs), 0, -1):
                if tuple(segs[:i]) in modules:
                    best = tuple(segs[:i])
                    break
            if best is None or best == mod:
                continue
            # A parent naming its own descendants (declarations, re-exports) is not a use.
            if best[: len(mod)] == mod:
                continue
            edges[mod].add(best)
    # Tarjan's strongly connected components.
    index, low, stack, on, sccs, counter = {}, {}, [], set(), [], [0]

    def strong(v):
        index[v] = low[v] = counter[0]
        counter[0] += 1
        stack.append(v)
        on.add(v)
        for w in sorted(edges[v]):
            if w not in index:
                strong(w)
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
            sccs.append(comp)

    sys.setrecursionlimit(10000)
    for v in sorted(modules):
        if v not in index:
            strong(v)
    circles = [sorted(c) for c in sccs if len(c) > 1]
    for c in circles:
        names = ["/".join(m) or "crate" for m in c]
        print("circle:", " <-> ".join(names))
        for a in c:
            for b in sorted(edges[a]):
                if b in c:
                    print("   ", "/".join(a), "->", "/".join(b))
    print(f"{len(modules)} modules, {sum(len(e) for e in edges.values())} edges, {len(circles)} circles")
    return 1 if circles else 0


if __name__ == "__main__":
    sys.exit(main())
