#!/usr/bin/env python3
"""The module-cycle audit of the crate's sources (`.ci/run` runs it; ARCHITECTURE.md's
"Imports point down" is the rule it checks).

It owns one question: do two modules import each other? It reads `src/**/*.rs` (the
library from `src/lib.rs`, the binary from `src/main.rs`), builds the module tree from the
`mod` declarations (files and inline `mod x { ... }`), and collects every path a module
names: `use` trees (`crate::`, `super::`, `self::`, a child module's name) and `crate::a::b`,
`super::a`, `octosurf::a` (the binary) or `child::a` paths in code, resolving names a module
re-exports (`pub use child::X`, and private imports its children see) to the module that
defines them. An import from module A to module B is an edge between the two siblings just
below their deepest common ancestor (`poisson/relax/row_major.rs` naming
`crate::poisson::system::X` is `relax -> system` under `poisson`; `pipeline::status` naming
`crate::poisson::storage` is `pipeline -> poisson` at the top); an ancestor naming its
descendant, or the reverse, is no edge. Every strongly connected component of more than one
module at any level is a cycle: it prints each with the imports that make it (file, line,
path) and exits 1; 0 when there is none.

Code under `#[cfg(test)]` (test modules, files declared as such, single items) is left out:
a cycle only tests make is not one. The binary's `cli` is a top-level leaf (nothing imports
it), so only cycles inside it are reported there. Comments, doc comments and string literals
are stripped first, so a path in documentation is no import.

Usage: python3 tools/module_cycles.py [CRATE_DIR]   (default: the crate this file is in)
Standard library only.
"""

import re
import sys
from collections import defaultdict
from pathlib import Path

IDENT = r"[A-Za-z_][A-Za-z0-9_]*"
KEYWORD_STARTS = {"crate", "$crate", "super", "self"}


def strip_code(text):
    """`text` with comments, strings and char literals blanked (newlines kept, so lines
    still count), lifetimes left alone."""
    out = []
    i, n = 0, len(text)
    while i < n:
        c = text[i]
        nxt = text[i + 1] if i + 1 < n else ""
        if c == "/" and nxt == "/":
            j = text.find("\n", i)
            j = n if j < 0 else j
            out.append(" " * (j - i))
            i = j
        elif c == "/" and nxt == "*":
            depth, j = 1, i + 2
            while j < n and depth:
                if text.startswith("/*", j):
                    depth, j = depth + 1, j + 2
                elif text.startswith("*/", j):
                    depth, j = depth - 1, j + 2
                else:
                    j += 1
            out.append(blank(text[i:j]))
            i = j
        elif c == "r" and re.match(r'r#*"', text[i:]) and starts_literal(text, i):
            m = re.match(r'r(#*)"', text[i:])
            end = text.find('"' + m.group(1), i + len(m.group(0)))
            j = n if end < 0 else end + 1 + len(m.group(1))
            out.append(blank(text[i:j]))
            i = j
        elif c == '"':
            j = i + 1
            while j < n and text[j] != '"':
                j += 2 if text[j] == "\\" else 1
            out.append(blank(text[i : j + 1]))
            i = j + 1
        elif c == "'":
            m = re.match(r"'(\\u\{[0-9a-fA-F]+\}|\\x[0-9a-fA-F]{2}|\\.|[^\\'\n])'", text[i:])
            if m:
                out.append(" " * len(m.group(0)))
                i += len(m.group(0))
            else:  # a lifetime or a label
                out.append(c)
                i += 1
        else:
            out.append(c)
            i += 1
    return "".join(out)


def starts_literal(text, i):
    """True when the `r` at `i` begins a raw string (`r"`, `br"`), not an identifier's end."""
    j = i - 1 if text[i - 1 : i] == "b" else i
    before = text[j - 1 : j] if j > 0 else ""
    return not (before.isalnum() or before == "_")


def blank(s):
    return re.sub(r"[^\n]", " ", s)


def item_end(text, start):
    """The end of the item starting at `start`: past its first `;` or `{...}` at depth 0."""
    depth, i, n = 0, start, len(text)
    while i < n:
        c = text[i]
        if c in "([":
            depth += 1
        elif c in ")]":
            depth -= 1
        elif c == ";" and depth == 0:
            return i + 1
        elif c == "{" and depth == 0:
            return matching_brace(text, i) + 1
        i += 1
    return n


def matching_brace(text, open_at):
    depth = 0
    for i in range(open_at, len(text)):
        if text[i] == "{":
            depth += 1
        elif text[i] == "}":
            depth -= 1
            if depth == 0:
                return i
    return len(text) - 1


CFG_TEST = re.compile(r"#\s*\[\s*cfg\s*\(\s*test\s*\)\s*\]")
ATTRIBUTE = re.compile(r"\s*#\s*!?\s*\[")


def drop_test_code(text):
    """`text` with every `#[cfg(test)]` item blanked (a test module declared as a file,
    `#[cfg(test)] mod tests;`, included: its file is then never read)."""
    while True:
        m = CFG_TEST.search(text)
        if not m:
            return text
        i = m.end()
        # Further attributes before the item.
        while True:
            a = ATTRIBUTE.match(text, i)
            if not a:
                break
            depth, j = 0, a.end() - 1
            while j < len(text):
                if text[j] == "[":
                    depth += 1
                elif text[j] == "]":
                    depth -= 1
                    if depth == 0:
                        break
                j += 1
            i = j + 1
        end = item_end(text, i)
        text = text[: m.start()] + blank(text[m.start() : end]) + text[end:]


class Module:
    def __init__(self, path, file, crate):
        self.path = path  # tuple of names below the crate root
        self.file = file
        self.crate = crate  # "lib" or "bin"
        self.children = {}
        self.uses = {}  # name -> absolute path (tuple), or None for an external name
        self.globs = []  # absolute paths of `use x::*`
        self.defs = set()
        self.refs = []  # (absolute path, line, the path as written)


MOD_DECL = re.compile(r"(?:\bpub(?:\s*\([^)]*\))?\s+)?\bmod\s+(" + IDENT + r")\s*(;|\{)")


class Crate:
    def __init__(self, root_dir):
        self.src = root_dir / "src"
        self.modules = {}  # (crate, path) -> Module

    def load(self, crate, root_file):
        self.load_file(crate, (), root_file, is_root=True)

    def load_file(self, crate, path, file, is_root=False):
        text = strip_code(file.read_text(encoding="utf-8"))
        text = drop_test_code(text)
        self.load_text(crate, path, file, text, 0, is_root)

    def load_text(self, crate, path, file, text, offset_line, is_root):
        module = Module(path, file, crate)
        self.modules[(crate, path)] = module
        # Inline modules first, blanked from this module's text once read.
        pos = 0
        while True:
            m = MOD_DECL.search(text, pos)
            if not m:
                break
            name = m.group(1)
            if m.group(2) == ";":
                pos = m.end()
                child_file = self.child_file(file, name, is_root)
                if child_file is None:
                    print(f"warning: {file}: no file for `mod {name};`", file=sys.stderr)
                    continue
                module.children[name] = path + (name,)
                self.load_file(crate, path + (name,), child_file)
            else:
                open_at = m.end() - 1
                close = matching_brace(text, open_at)
                body = text[open_at + 1 : close]
                line = offset_line + text.count("\n", 0, open_at)
                module.children[name] = path + (name,)
                # (A `mod x;` inside an inline module is not looked for: the crate has none.)
                self.load_text(crate, path + (name,), file, body, line, False)
                text = text[: m.start()] + blank(text[m.start() : close + 1]) + text[close + 1 :]
                pos = m.start()
        module.text = text
        module.offset_line = offset_line

    def child_file(self, file, name, is_root):
        base = file.parent if is_root or file.name == "mod.rs" else file.parent / file.stem
        for candidate in (base / f"{name}.rs", base / name / "mod.rs"):
            if candidate.is_file():
                return candidate
        return None

    # -- reading the paths ----------------------------------------------------------

    def absolute(self, module, segments):
        """`segments` as written in `module`, from its crate's root, or None when they name
        something outside the crate (std, another crate)."""
        segs = list(segments)
        if not segs:
            return None
        first = segs[0]
        if first in ("crate", "$crate"):
            return ("lib" if first == "$crate" else module.crate, tuple(segs[1:]))
        if first == "octosurf" and module.crate == "bin":
            return ("lib", tuple(segs[1:]))
        if first in ("super", "self"):
            base = list(module.path)
            while segs and segs[0] in ("super", "self"):
                if segs.pop(0) == "super":
                    if not base:
                        return None
                    base.pop()
            return (module.crate, tuple(base + segs))
        if first in module.children:
            return (module.crate, module.path + tuple(segs))
        if first in module.uses:
            target = module.uses[first]
            if target is None:
                return None
            return (target[0], target[1] + tuple(segs[1:]))
        return None

    def read_uses(self, module):
        text = module.text
        refs_text = list(text)
        for m in re.finditer(r"\buse\s+", text):
            if m.start() > 0 and re.match(r"[\w$]", text[m.start() - 1]):
                continue
            end = item_end(text, m.end())
            tree = text[m.end() : end].rstrip(";")
            line = module.offset_line + text.count("\n", 0, m.start()) + 1
            for segments, alias, glob in use_leaves(tree):
                target = self.absolute(module, segments)
                if glob:
                    if target is not None:
                        module.globs.append(target)
                        module.refs.append((target, line, "::".join(segments) + "::*"))
                    continue
                name = alias or segments[-1]
                if name != "_":
                    module.uses[name] = target
                if target is not None:
                    module.refs.append((target, line, "::".join(segments)))
            for k in range(m.start(), end):
                if refs_text[k] != "\n":
                    refs_text[k] = " "
        module.code = "".join(refs_text)

    def read_defs(self, module):
        for m in re.finditer(
            r"\b(?:fn|struct|enum|trait|type|const|static|union)\s+(" + IDENT + r")", module.text
        ):
            module.defs.add(m.group(1))
        for m in re.finditer(r"\bmacro_rules!\s*(" + IDENT + r")", module.text):
            module.defs.add(m.group(1))

    def read_paths(self, module):
        pattern = re.compile(
            r"(?<![\w$.:])(\$?" + IDENT + r")((?:\s*::\s*" + IDENT + r")+)"
        )
        for m in pattern.finditer(module.code):
            first = m.group(1)
            rest = [s.strip() for s in m.group(2).split("::")[1:]]
            if first not in KEYWORD_STARTS and first != "octosurf":
                if first not in module.children and first not in module.uses:
                    continue
            segments = [first] + rest
            target = self.absolute(module, segments)
            if target is None:
                continue
            line = module.offset_line + module.code.count("\n", 0, m.start()) + 1
            module.refs.append((target, line, "::".join(segments)))

    def resolve(self, target, seen=0):
        """The module a path names: the deepest module along it, following the names that
        module imports or re-exports (`use`, `pub use`, globs) to where they come from."""
        crate, segs = target
        cur = ()
        for i, seg in enumerate(segs):
            module = self.modules.get((crate, cur))
            if module is None:
                return (crate, cur)
            if seg in module.children:
                cur = module.children[seg]
                continue
            if seen > 16:
                return (crate, cur)
            if seg in module.uses and seg not in module.defs:
                alias = module.uses[seg]
                if alias is None:
                    return (crate, cur)
                return self.resolve((alias[0], alias[1] + tuple(segs[i + 1 :])), seen + 1)
            if seg not in module.defs:
                for glob in module.globs:
                    g = self.resolve(glob, seen + 1)
                    gm = self.modules.get(g)
                    if gm is not None and gm is not module and (seg in gm.defs or seg in gm.uses):
                        return self.resolve((g[0], g[1] + tuple(segs[i:])), seen + 1)
            return (crate, cur)
        return (crate, cur)

    def analyse(self):
        for module in self.modules.values():
            self.read_defs(module)
        # The uses of a module may name another module's imports: read all first.
        for module in self.modules.values():
            self.read_uses(module)
        for module in self.modules.values():
            self.read_paths(module)
        # level (crate, path of the parent) -> {from: {to: [(file, line, written)]}}
        edges = defaultdict(lambda: defaultdict(lambda: defaultdict(list)))
        for module in self.modules.values():
            for target, line, written in module.refs:
                crate, to = self.resolve(target)
                a, b = module.path, to
                if module.crate != crate:
                    # The binary naming the library: its top-level module to the library's,
                    # one level of its own ("the binary's cli imports anything").
                    if b:
                        level = ("top", ())
                        edges[level][("bin",) + a[:1]][("lib",) + b[:1]].append(
                            (module.file, line, written)
                        )
                    continue
                common = 0
                while common < min(len(a), len(b)) and a[common] == b[common]:
                    common += 1
                if common == len(a) or common == len(b):
                    continue  # an ancestor and its descendant
                if common == 0 and crate == "lib":
                    level = ("top", ())
                    frm, to_ = ("lib", a[0]), ("lib", b[0])
                else:
                    level = (crate, a[:common])
                    frm, to_ = a[common], b[common]
                edges[level][frm][to_].append((module.file, line, written))
        return edges


def use_leaves(tree):
    """The leaves of a `use` tree: (segments, alias, is_glob)."""
    tree = re.sub(r"\s+", " ", tree).strip()
    tree = re.sub(r"^(?:pub(?:\s*\([^)]*\))?\s+)", "", tree)
    tree = re.sub(r"^::", "", tree)
    return list(leaves(tree, []))


def split_top(s):
    depth, part, parts = 0, [], []
    for c in s:
        if c == "{":
            depth += 1
        elif c == "}":
            depth -= 1
        if c == "," and depth == 0:
            parts.append("".join(part))
            part = []
        else:
            part.append(c)
    parts.append("".join(part))
    return [p.strip() for p in parts if p.strip()]


def leaves(tree, prefix):
    tree = tree.strip()
    brace = tree.find("{")
    if brace >= 0:
        head = [s.strip() for s in tree[:brace].split("::") if s.strip()]
        inner = tree[brace + 1 : tree.rfind("}")]
        for part in split_top(inner):
            yield from leaves(part, prefix + head)
        return
    alias = None
    m = re.match(r"(.*?)\s+as\s+(" + IDENT + r")$", tree)
    if m:
        tree, alias = m.group(1), m.group(2)
    segs = [s.strip() for s in tree.split("::") if s.strip()]
    if segs and segs[-1] == "*":
        yield (prefix + segs[:-1], None, True)
    elif segs == ["self"]:
        if prefix:
            yield (prefix, alias, False)
    elif segs:
        yield (prefix + segs, alias, False)


def strongly_connected(graph):
    """Tarjan's strongly connected components of `graph` (node -> set of nodes)."""
    index, low, on_stack, stack, out = {}, {}, set(), [], []
    counter = [0]
    nodes = set(graph) | {t for ts in graph.values() for t in ts}

    def visit(v):
        index[v] = low[v] = counter[0]
        counter[0] += 1
        stack.append(v)
        on_stack.add(v)
        for w in sorted(graph.get(v, ()), key=str):
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on_stack:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            component = []
            while True:
                w = stack.pop()
                on_stack.discard(w)
                component.append(w)
                if w == v:
                    break
            out.append(sorted(component, key=str))

    sys.setrecursionlimit(10000)
    for v in sorted(nodes, key=str):
        if v not in index:
            visit(v)
    return out


def name(level, node):
    if level[0] == "top":
        crate, top = node[0], node[1:]
        return ("(binary) " if crate == "bin" else "") + "::".join(top)
    return "::".join(level[1] + (node,))


def main(argv):
    root = Path(argv[1]) if len(argv) > 1 else Path(__file__).resolve().parent.parent
    crate = Crate(root)
    crate.load("lib", crate.src / "lib.rs")
    if (crate.src / "main.rs").is_file():
        crate.load("bin", crate.src / "main.rs")
    edges = crate.analyse()
    cycles = 0
    for level in sorted(edges, key=str):
        graph = {a: set(bs) for a, bs in edges[level].items()}
        for component in strongly_connected(graph):
            if len(component) < 2:
                continue
            cycles += 1
            members = set(component)
            where = "the top level" if level[0] == "top" else "::".join(level[1]) or "crate"
            names = ", ".join(name(level, n) for n in component)
            print(f"cycle in {where}: {names}")
            for a in component:
                for b in sorted(edges[level][a], key=str):
                    if b not in members:
                        continue
                    imports = edges[level][a][b]
                    file, line, written = imports[0]
                    more = f" (and {len(imports) - 1} more)" if len(imports) > 1 else ""
                    rel = Path(file).relative_to(root) if Path(file).is_absolute() else file
                    print(
                        f"  {name(level, a)} -> {name(level, b)}: {rel}:{line} {written}{more}"
                    )
    modules = len(crate.modules)
    if cycles:
        print(f"{cycles} module cycle(s) among {modules} modules", file=sys.stderr)
        return 1
    print(f"no module cycles among {modules} modules")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv))
