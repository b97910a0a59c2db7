#!/usr/bin/env python3
"""The shape of src/: every function short enough to read at once, and the layers without cycles.

    python3 .ci/shape.py [SRC] [--max-fn N]

Checks (exit 1 where one fails, with what and where):
1. no function over N lines (default 100), outside `#[cfg(test)]` modules;
2. no cycle between the top-level modules of the crate (`crate::a` used in `b` and `crate::b` in `a`,
   or longer), the imports read from `use crate::...`, `crate::...` paths and `super::...` paths;
3. no cycle between files: a file uses the file of every module it names (`super::x`, `crate::m::x`,
   `crate::m` for an item that `m`'s own file defines or re-exports), except that a folder's `mod.rs`
   assembles its children (declares, re-exports and calls them): its uses of its own children are
   not edges. So two siblings may not use each other, nor a child and the parent's other children
   through the parent, while a child may use an item its parent defines.

It prints the longest functions and each module's dependencies, so that docs/design.md's table can be
checked against it.
"""
import os
import re
import sys
from collections import defaultdict


def strip(text):
    """Comments, strings and char literals blanked (newlines kept), so braces and paths can be read."""
    out, i, n = [], 0, len(text)
    while i < n:
        c = text[i]
        if text.startswith("//", i):
            j = text.find("\n", i)
            j = n if j < 0 else j
            i = j
        elif text.startswith("/*", i):
            j = text.find("*/", i + 2)
            j = n if j < 0 else j + 2
            out.append("\n" * text.count("\n", i, j))
            i = j
        elif c == "r" and re.match(r'r#*"', text[i:i + 10]) and (i == 0 or not (text[i - 1].isalnum() or text[i - 1] == "_")):
            hashes = re.match(r'r(#*)"', text[i:]).group(1)
            end = '"' + hashes
            j = text.find(end, i + 2 + len(hashes))
            j = n if j < 0 else j + len(end)
            out.append('""' + "\n" * text.count("\n", i, j))
            i = j
        elif c == '"':
            j = i + 1
            while j < n and text[j] != '"':
                j += 2 if text[j] == "\\" else 1
            out.append('""' + "\n" * text.count("\n", i, j))
            i = j + 1
        elif c == "'" and re.match(r"'(\\.|[^'\\\n])'", text[i:i + 4]):
            m = re.match(r"'(\\.|[^'\\\n])'", text[i:])
            out.append("' '")
            i += len(m.group(0))
        else:
            out.append(c)
            i += 1
    return "".join(out)


def block_end(text, i):
    """The index after the brace block that opens at or after `i`."""
    i = text.index("{", i)
    depth = 0
    while i < len(text):
        depth += {"{": 1, "}": -1}.get(text[i], 0)
        i += 1
        if depth == 0:
            return i
    return i


def test_spans(text):
    return [(m.start(), block_end(text, m.end() - 1))
            for m in re.finditer(r"#\[cfg\(test\)\]\s*(?:pub(?:\([^)]*\))?\s+)?mod\s+\w+\s*\{", text)]


def functions(text):
    """(name, first line, lines) of every fn with a body outside test modules."""
    spans = test_spans(text)
    out = []
    for m in re.finditer(r"\bfn\s+(\w+)", text):
        if any(a <= m.start() < b for a, b in spans):
            continue
        i, depth = m.end(), 0
        while i < len(text):
            ch = text[i]
            if ch in "([<":
                depth += 1 if ch != "<" else 0
            if ch in ")]":
                depth -= 1
            if depth == 0 and ch in "{;":
                break
            i += 1
        if i >= len(text) or text[i] == ";":
            continue
        end = block_end(text, i)
        first, last = text.count("\n", 0, m.start()) + 1, text.count("\n", 0, end) + 1
        out.append((m.group(1), first, last - first + 1))
    return out


def module_path(rel):
    parts = rel[:-3].split("/")
    if parts[-1] in ("mod", "lib", "main"):
        parts = parts[:-1]
    return parts


def expand(tree, prefix, out):
    """The paths of a `use` tree (`a::{b, c::{d}}`)."""
    tree = tree.strip()
    if not tree:
        return
    m = re.match(r"^((?:\w+::)*)\{(.*)\}$", tree, re.S)
    if m:
        head = [p for p in m.group(1).split("::") if p]
        depth, cur = 0, ""
        for ch in m.group(2):
            if ch == "{":
                depth += 1
            elif ch == "}":
                depth -= 1
            if ch == "," and depth == 0:
                expand(cur, prefix + head, out)
                cur = ""
            else:
                cur += ch
        expand(cur, prefix + head, out)
        return
    out.append(prefix + [p for p in tree.split(" as ")[0].split("::") if p and p != "self"])


def uses(text, me, children):
    """Absolute module paths (lists) that a file at module path `me` uses."""
    paths = []
    stripped = text
    for m in re.finditer(r"\buse\s+([^;]+);", stripped, re.S):
        tree = m.group(1).strip()
        if tree.startswith("crate::"):
            expand(tree[len("crate::"):], [], paths)
        elif tree.startswith("super::") or tree.startswith("self::"):
            k = 0
            rest = tree
            while rest.startswith("super::"):
                k += 1
                rest = rest[len("super::"):]
            if rest.startswith("self::"):
                rest = rest[len("self::"):]
            base = list(me[:len(me) - k]) if k else list(me)
            expand(rest, base, paths)
        else:
            first = re.split(r"::|\s", tree, maxsplit=1)[0]
            if first in children and not re.match(r"\s*pub\b", stripped[max(0, m.start() - 12):m.start()].split("\n")[-1] + "use"):
                expand(tree, list(me), paths)
    for m in re.finditer(r"(?<![\w:])crate::((?:\w+::)*\w+)", stripped):
        paths.append(m.group(1).split("::"))
    for m in re.finditer(r"(?<![\w:])((?:super::)+)((?:\w+::)*\w+)", stripped):
        k = m.group(1).count("super")
        paths.append(list(me[:len(me) - k]) + m.group(2).split("::"))
    for m in re.finditer(r"(?<![\w:])(\w+)::\w+", stripped):
        if m.group(1) in children:
            line_start = stripped.rfind("\n", 0, m.start()) + 1
            line = stripped[line_start:stripped.find("\n", m.start())]
            if re.match(r"\s*(pub(\([^)]*\))?\s+)?(use|mod)\b", line):
                continue
            paths.append(list(me) + [m.group(1)])
    return paths


def cycles(graph):
    """The strongly connected components of more than one node (Tarjan)."""
    index, low, stack, on, out, counter = {}, {}, [], set(), [], [0]

    def visit(v):
        index[v] = low[v] = counter[0]
        counter[0] += 1
        stack.append(v)
        on.add(v)
        for w in graph.get(v, ()):
            if w not in index:
                visit(w)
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
            if len(comp) > 1:
                out.append(sorted(comp))

    sys.setrecursionlimit(10000)
    for v in list(graph):
        if v not in index:
            visit(v)
    return out


def read_layers(path):
    """Module -> layer, from the table between the `layers: begin` and `layers: end` markers."""
    if not os.path.exists(path):
        return {}
    text = open(path, encoding="utf-8").read()
    m = re.search(r"<!-- layers: begin.*?-->(.*?)<!-- layers: end -->", text, re.S)
    out = {}
    for row in (m.group(1) if m else "").splitlines():
        cells = [c.strip() for c in row.strip().strip("|").split("|")]
        if len(cells) >= 2 and cells[0].isdigit():
            for name in re.findall(r"`(\w+)`", cells[1]):
                out[name] = int(cells[0])
    return out


def main():
    args = sys.argv[1:]
    max_fn = 100
    if "--max-fn" in args:
        k = args.index("--max-fn")
        max_fn = int(args[k + 1])
        del args[k:k + 2]
    src = args[0] if args else os.path.join(os.path.dirname(__file__), "..", "src")
    files = {}
    for root, _, names in os.walk(src):
        for name in names:
            if name.endswith(".rs"):
                path = os.path.join(root, name)
                rel = os.path.relpath(path, src).replace(os.sep, "/")
                files[rel] = strip(open(path, encoding="utf-8").read())
    modules = {tuple(module_path(rel)): rel for rel in files}
    failures = []
    # 1. Functions.
    long = []
    for rel, text in files.items():
        for name, line, n in functions(text):
            long.append((n, f"{rel}:{line}", name))
    long.sort(reverse=True)
    print("longest functions (lines, outside test modules):")
    for n, where, name in long[:10]:
        print(f"  {n:4} {where} {name}")
    failures += [f"{where} `{name}` has {n} lines (at most {max_fn})" for n, where, name in long if n > max_fn]
    # 2. and 3. The graphs. A folder's re-exports (`pub use child::{A, B}`) lead to the child's file.
    reexports = {}
    for rel, text in files.items():
        me = tuple(module_path(rel))
        for m in re.finditer(r"\bpub\s+use\s+(\w+)::([^;]+);", text, re.S):
            if me + (m.group(1),) in modules:
                items = []
                expand(m.group(2), [], items)
                for item in items:
                    if item:
                        reexports[me + (item[-1],)] = me + (m.group(1),)
    top = defaultdict(set)
    by_file = defaultdict(set)
    for rel, text in files.items():
        me = tuple(module_path(rel))
        children = {m[len(me)] for m in modules if len(m) == len(me) + 1 and m[:len(me)] == me}
        for path in uses(text, me, children):
            # The longest module prefix of the path that is a file of the crate.
            target = None
            for k in range(len(path), 0, -1):
                if tuple(path[:k]) in modules:
                    target = tuple(path[:k])
                    break
            if target is None:
                continue
            if len(path) > len(target) and target + (path[len(target)],) in reexports:
                target = reexports[target + (path[len(target)],)]
            if target == me:
                continue
            if me and target[0] != me[0]:
                top[me[0]].add(target[0])
            # A folder's mod.rs assembles its children: its uses of them are not edges.
            if rel.endswith("mod.rs") and len(target) > len(me) and target[:len(me)] == me:
                continue
            by_file[rel].add(modules[target])
    print("top-level modules and what they use:")
    for m in sorted(top):
        print(f"  {m}: {', '.join(sorted(top[m]))}")
    # 4. The layers of docs/design.md: a module uses only modules of lower layers.
    layers = read_layers(os.path.join(src, "..", "docs", "design.md"))
    tops = {m[0] for m in modules if m}
    for m in sorted(tops):
        if m not in layers:
            failures.append(f"module `{m}` is not in the layer table of docs/design.md")
    for m, used in sorted(top.items()):
        for u in sorted(used):
            if m in layers and u in layers and layers[u] >= layers[m]:
                failures.append(
                    f"`{m}` (layer {layers[m]}) uses `{u}` (layer {layers[u]}): only lower layers (docs/design.md)"
                )
    for c in cycles({k: sorted(v) for k, v in top.items()}):
        failures.append(f"top-level modules import each other: {' <-> '.join(c)}")
    for c in cycles({k: sorted(v) for k, v in by_file.items()}):
        failures.append(f"files import each other: {' <-> '.join(c)}")
    if failures:
        print("\nshape: FAILED")
        for f in failures:
            print(f"  {f}")
        sys.exit(1)
    print(f"\nshape: OK (no function over {max_fn} lines, no cycle between modules or files)")


if __name__ == "__main__":
    main()
