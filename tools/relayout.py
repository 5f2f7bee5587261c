#!/usr/bin/env python3
"""Move the flat ``piezo_control`` package into subpackages by concern (a codemod).

Run it once, from anywhere, on a clean checkout::

    python tools/relayout.py --dry-run     # print the plan (mapping, warnings); change nothing
    python tools/relayout.py               # move with ``git mv``, rewrite, stage; no commit
    python tools/relayout.py --check       # after the move: static + import checks only

What it does, deterministically (files in ``git ls-files`` order):

1. every relative import inside ``piezo_control/`` is re-targeted: its module is resolved
   in the old layout, mapped, and written relative to the file's *new* package
   (``from .params import X`` in ``smc.py`` becomes ``from ..model.params import X`` in
   ``controllers/smc.py``); ``from .. import sensing, laws`` is split by new parent
   (``from ..sensing import sensor as sensing`` / ``from ..controllers import laws``);
2. ``from piezo_control import montecarlo as mc`` (a *module* imported from a package)
   is split the same way, in every scanned file;
3. every dotted ``piezo_control.<old>`` reference (imports, strings such as monkeypatch
   targets, docstrings, reST roles, ``automodule::``, pyproject.toml) and every path
   ``piezo_control/<old>.py`` is rewritten through the old->new map, longest match first,
   word-boundary aware. ``piezo_control.simulate``/``compare``/``tune``/``identify``
   without a following ``.name`` is the public *function* and is left alone, except in a
   module context (``from``/``import``, ``automodule::``/``currentmodule::``, ``:mod:``, a
   string that is exactly the module path);
4. in ``__init__.py`` files, strings ``".x"`` (a PEP 562 name->module table) are
   re-targeted like relative imports;
5. ``git mv`` every module, new subpackages get an ``__init__.py`` with a docstring (no
   re-exports), long docstring/comment lines are re-wrapped, ``ruff check --fix
   --select I`` sorts the touched import blocks, and everything is staged.

It refuses to run on a tree where any rule is already applied (or half applied), on a dirty
tree (``--allow-dirty`` to override) and prints, loudly, every top-level module it has no
rule for (such a module stays where it is; ``--map old=new`` adds a rule on the command
line, e.g. ``--map assess=analysis.assess``).
"""

from __future__ import annotations

import argparse
import ast
import io
import re
import shutil
import subprocess
import sys
import textwrap
import tokenize
from pathlib import Path

PKG = "piezo_control"
LINE_LENGTH = 100

#: old top-level name (module or package, relative to ``piezo_control``) -> new dotted name
RULES = {
    # model: the plant's equations and parameters, no python-control blocks
    "params": "model.params",
    "hysteresis": "model.hysteresis",
    "_mechanics": "model._mechanics",
    "reference": "model.reference",
    "uncertainty": "model.uncertainty",
    # controllers
    "smc": "controllers.smc",
    "laws": "controllers.laws",
    "triggers": "controllers.triggers",
    "baselines": "controllers.baselines",
    # sensing
    "sensing": "sensing.sensor",
    "estimators": "sensing.estimators",
    # engine (existing package) gains the scalar loop and its response
    "simulate": "engine.simulation",
    "response": "engine.response",
    # python-control blocks of the plant
    "plant": "blocks.plant",
    # analysis of one design
    "analysis": "analysis.theorems",
    "robustness": "analysis.robustness",
    "linear": "analysis.linear",
    "describing": "analysis.describing",
    "metrics": "analysis.metrics",
    "_report": "analysis._report",
    "plots": "analysis.plots",
    # studies over many runs
    "montecarlo": "studies.montecarlo",
    "compare": "studies.comparison",
    "tune": "studies.tuning",
    "tune_metrics": "studies.tune_metrics",
    "tune_result": "studies.tune_result",
    "spec": "studies.spec",
    "assessment": "studies.assessment",
    "montecarlo_result": "studies.montecarlo_result",
    "parallel": "studies.parallel",
    # identification (the package; its function ``identify`` shadowed it)
    "identify": "identification",
    # files
    "data": "io.data",
    "stagefile": "io.stagefile",
    "_io": "io._atomic",
    "userfile": "io.userfile",
    # code export
    "export": "export.ccode",
    "_export_c_templates": "export._c_templates",
    # the paper's reproduction
    "reproduce": "reproduce.paper",
    "reproduce_stage": "reproduce.real_stage",
}

#: top-level names that stay where they are, on purpose
KEEP = {"__init__", "__main__", "_validate", "_interrupt", "_version", "control", "design", "cli",
        "engine"}

#: docstrings of the new subpackages (one paragraph each)
PACKAGE_DOCS = {
    "model": "The plant model: validated parameter sets, the Bouc-Wen hysteresis element "
             "(2), the closed-form mechanics of (1), reference trajectories and parameter "
             "uncertainty. Pure numerics: the python-control blocks are in "
             ":mod:`piezo_control.blocks`.",
    "controllers": "The controllers: sliding-mode control (8), the event-triggered ETSMC "
                   "(14) with its trigger rules (21), robust variants of the law, and the "
                   "baseline controllers it is compared with.",
    "sensing": "Sensing on a real stage: a noisy, quantised position measurement and the "
               "velocity estimators that turn it into the state a controller needs.",
    "blocks": "The piezo stage as python-control blocks (continuous and sampled) and its "
              "small-signal (branch) linearisation.",
    "analysis": "Analysis of one design: the conditions and bounds of Theorems 1-3, "
                "robustness to model error, linear and describing-function analysis, "
                "tracking and event metrics, and standard plots.",
    "studies": "Studies over many runs: Monte Carlo over mismatched stages, the comparison "
               "with the baselines, and robust tuning of an ETSMC design for a "
               "specification.",
    "io": "Files: measurement records (``t,u,y`` CSV and a third-party format), the "
          "versioned stage-model file, and atomic output (a file is complete or absent).",
    "export": "Code export: the sampled ETSMC as plain C99 for a controller board.",
    "reproduce": "Reproduction of the paper's Section IV (step and sinusoid), and the "
                 "paper's design on a real stage.",
}

#: text files scanned for references (besides everything under piezo_control/)
SCAN_DIRS = ("piezo_control", "tests", "docs", "examples", "benchmarks", "tools", ".ci")
SCAN_FILES = ("README.md", "pyproject.toml", "conftest.py", "setup.cfg", "tox.ini",
              "noxfile.py", "setup.py")
SCAN_EXT = {".py", ".rst", ".md", ".toml", ".txt", ".cfg", ".ini", ".yml", ".yaml", ""}
SKIP_PREFIX = ("docs/data/", "docs/_build/", "docs/auto_examples/", "docs/gen_modules/")
#: this codemod and its own test: never rewritten
SELF = ("tools/relayout.py", "tests/test_relayout.py")


class RelayoutError(SystemExit):
    def __init__(self, msg):
        super().__init__(f"relayout: error: {msg}")


def warn(msg):
    print(f"relayout: WARNING: {msg}", file=sys.stderr)


# --------------------------------------------------------------------------------------
# the map
# --------------------------------------------------------------------------------------
def module_name(relpath):
    """``piezo_control/identify/fit.py`` -> (``piezo_control.identify.fit``, is_package)."""
    parts = list(Path(relpath).with_suffix("").parts)
    if parts[-1] == "__init__":
        return ".".join(parts[:-1]), True
    return ".".join(parts), False


def build_map(py_files, rules):
    """The old->new map of every module and package (dotted, absolute)."""
    mapping = {}
    for rel in py_files:
        old, _ = module_name(rel)
        parts = old.split(".")
        if len(parts) > 1 and parts[1] in rules:
            new = ".".join([PKG, rules[parts[1]], *parts[2:]])
        else:
            new = old
        mapping[old] = new
    return mapping


def new_path(relpath, mapping):
    old, is_pkg = module_name(relpath)
    parts = mapping[old].split(".")
    return str(Path(*parts, "__init__.py")) if is_pkg else str(Path(*parts).with_suffix(".py"))


def bound_attributes(init_src):
    """Names a package's ``__init__`` binds to *objects* (not its own submodules).

    ``from .x import y`` binds ``y``; module-level defs, assignments, ``__all__`` entries
    and the keys of a string->string table (a PEP 562 lazy table) count too. ``from . import
    x`` binds a submodule and is not counted.
    """
    names = set()
    tree = ast.parse(init_src)
    for node in tree.body:
        if isinstance(node, ast.ImportFrom) and node.module:
            names.update(a.asname or a.name for a in node.names)
        elif isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef, ast.ClassDef)):
            names.add(node.name)
        elif isinstance(node, (ast.Assign, ast.AnnAssign)):
            targets = node.targets if isinstance(node, ast.Assign) else [node.target]
            for t in targets:
                for e in ast.walk(t):
                    if isinstance(e, ast.Name):
                        names.add(e.id)
            value = node.value
            if isinstance(value, (ast.List, ast.Tuple)) and any(
                    isinstance(t, ast.Name) and t.id == "__all__" for t in targets):
                names.update(e.value for e in value.elts
                             if isinstance(e, ast.Constant) and isinstance(e.value, str))
            if isinstance(value, ast.Dict):
                for k, v in zip(value.keys, value.values, strict=True):
                    if (isinstance(k, ast.Constant) and isinstance(k.value, str)
                            and isinstance(v, ast.Constant) and isinstance(v.value, str)):
                        names.add(k.value)
    names.discard("__all__")
    return names


def relative(from_pkg, target):
    """The relative spelling of absolute module ``target`` from inside package ``from_pkg``."""
    a, b = from_pkg.split("."), target.split(".")
    c = 0
    while c < min(len(a), len(b)) and a[c] == b[c]:
        c += 1
    if c == 0:
        raise ValueError(f"{target} is outside {from_pkg}")
    return "." * (len(a) - c + 1) + ".".join(b[c:])


def resolve(package, level, module):
    base = package.split(".")
    base = base[:len(base) - level + 1]
    return ".".join(base + ([module] if module else []))


# --------------------------------------------------------------------------------------
# rewriting one file
# --------------------------------------------------------------------------------------
class Context:
    """The old->new map plus what is needed to read an import statement of the old tree."""

    def __init__(self, mapping, packages, attrs):
        self.mapping = mapping                      # old dotted -> new dotted
        self.packages = packages                    # old dotted names that are packages
        self.attrs = attrs                          # old package -> names bound to objects
        moved = {o: n for o, n in mapping.items() if o != n}
        self.moved = moved
        # ``piezo_control.X`` with a function ``X`` re-exported by the parent package
        self.ambiguous = {o for o in moved
                          if o.rsplit(".", 1)[-1] in attrs.get(o.rsplit(".", 1)[0], ())}
        keys = sorted(moved, key=lambda k: (-len(k), k))
        self.dotted = re.compile(
            r"(?<![\w.])(" + "|".join(re.escape(k) for k in keys) + r")(?![\w])"
        ) if keys else None
        self.path = re.compile(r"(?<![\w.\-])(" + re.escape(PKG) + r"(?:/\w+)+)(\.py\b|/)")

    def is_submodule(self, package, name):
        full = f"{package}.{name}"
        return full in self.mapping and name not in self.attrs.get(package, ())


_MODULE_CONTEXT = re.compile(
    r"(?:^\s*(?:(?:>>>|\.\.\.)\s+)?(?:from|import(?:\s+[\w.]+(?:\s+as\s+\w+)?\s*,)*)\s+"
    r"|::\s*|:mod:`~?|:mod:`[^`<]*<~?)$")


def _rewrite_dotted(text, ctx, start=0, end=None):
    """Apply the dotted-name and path rewrites to ``text[start:end]``."""
    end = len(text) if end is None else end
    seg = text[start:end]
    if ctx.dotted is None:
        return seg

    def sub(m):
        key = m.group(1)
        if key in ctx.ambiguous:
            after = text[start + m.end():start + m.end() + 2]
            if not re.match(r"[.:][A-Za-z_]", after):
                line_start = text.rfind("\n", 0, start + m.start()) + 1
                before = text[line_start:start + m.start()]
                q0 = text[start + m.start() - 1:start + m.start()]
                q1 = text[start + m.end():start + m.end() + 1]
                whole_string = q0 in "\"'" and q0 and q1 == q0
                if not (_MODULE_CONTEXT.search(before) or whole_string):
                    return key                          # the public function: unchanged
        return ctx.moved[key]

    seg = ctx.dotted.sub(sub, seg)

    def path_sub(m):
        dotted = m.group(1).replace("/", ".")
        # the longest moved module this path starts with
        parts = dotted.split(".")
        for i in range(len(parts), 1, -1):
            head = ".".join(parts[:i])
            if head in ctx.moved and (i < len(parts) or m.group(2) in ("/", ".py")):
                if i == len(parts) and m.group(2) == ".py" and head in ctx.packages:
                    continue
                if i == len(parts) and m.group(2) == "/" and head not in ctx.packages:
                    continue
                new = ctx.moved[head].replace(".", "/")
                rest = "/".join(parts[i:])
                return new + ("/" + rest if rest else "") + m.group(2)
        return m.group(0)

    return ctx.path.sub(path_sub, seg)


def _offsets(src):
    starts = [0]
    for line in src.splitlines(keepends=True):
        starts.append(starts[-1] + len(line))
    return starts


def _span(node, starts):
    return (starts[node.lineno - 1] + _col(node.lineno, node.col_offset, starts),
            starts[node.end_lineno - 1] + _col(node.end_lineno, node.end_col_offset, starts))


_SRC = {"text": ""}


def _col(lineno, col, starts):
    # ast columns are UTF-8 byte offsets; convert to str offsets on that line
    line = _SRC["text"][starts[lineno - 1]:starts[lineno] if lineno < len(starts) else None]
    return len(line.encode("utf-8")[:col].decode("utf-8", errors="ignore"))


def _import_edit(node, seg, ctx, file_pkg_old, file_pkg_new):
    """The new text of one ``from ... import ...`` statement, or None if it stays."""
    if node.level:
        target = resolve(file_pkg_old, node.level, node.module)
    else:
        target = node.module or ""
        if not (target == PKG or target.startswith(PKG + ".")):
            return None
    groups = {}                                     # new "from" module -> alias texts
    renamed = False
    for a in node.names:
        if a.name != "*" and ctx.is_submodule(target, a.name):
            parent, leaf = ctx.mapping[f"{target}.{a.name}"].rsplit(".", 1)
            local = a.asname or a.name
            text = leaf if leaf == local else f"{leaf} as {local}"
            renamed |= leaf != a.name
        else:
            parent = ctx.mapping.get(target, target)
            text = a.name if a.asname is None else f"{a.name} as {a.asname}"
        groups.setdefault(parent, []).append(text)
    if node.level:
        spelled = {g: relative(file_pkg_new, g) for g in groups}
        old_spelling = "." * node.level + (node.module or "")
    else:
        if list(groups) == [ctx.mapping.get(target, target)] and not renamed:
            return None                             # attributes only: the dotted rewrite
        spelled = {g: g for g in groups}
        old_spelling = node.module
    if len(groups) == 1 and not renamed:
        (new_mod,) = spelled.values()
        if new_mod == old_spelling:
            return None
        m = re.match(r"from\s+(\S+)(\s+import\b)", seg)
        return "from " + new_mod + m.group(2) + seg[m.end():]
    if "#" in seg:
        warn(f"comments inside a split import are dropped: {seg!r}")
    indent = " " * node.col_offset
    lines = [f"from {spelled[g]} import {', '.join(names)}" for g, names in groups.items()]
    return ("\n" + indent).join(lines)


def rewrite_source(src, ctx, relpath=None):
    """Rewrite one file's text (old layout -> new layout). ``relpath``: its old path."""
    if relpath is None or not relpath.endswith(".py"):
        return _rewrite_dotted(src, ctx)
    edits = []
    in_pkg = relpath.startswith(PKG + "/")
    try:
        tree = ast.parse(src)
    except SyntaxError:
        warn(f"{relpath}: not parseable, only the text rewrite applied")
        return _rewrite_dotted(src, ctx)
    _SRC["text"] = src
    starts = _offsets(src)
    if in_pkg:
        old_mod, is_pkg = module_name(relpath)
        pkg_old = old_mod if is_pkg else old_mod.rsplit(".", 1)[0]
        new_mod = ctx.mapping[old_mod]
        pkg_new = new_mod if is_pkg else new_mod.rsplit(".", 1)[0]
    else:
        is_pkg, pkg_old = False, PKG
        pkg_new = PKG
    for node in ast.walk(tree):
        if isinstance(node, ast.ImportFrom):
            if node.level and not in_pkg:
                continue
            a, b = _span(node, starts)
            new = _import_edit(node, src[a:b], ctx, pkg_old, pkg_new)
            if new is not None:
                edits.append((a, b, new))
        elif (in_pkg and is_pkg and isinstance(node, ast.Constant)
              and isinstance(node.value, str)):
            v = node.value
            if re.fullmatch(r"\.+[A-Za-z_]\w*(?:\.\w+)*", v):
                level = len(v) - len(v.lstrip("."))
                target = resolve(pkg_old, level, v[level:])
                if target in ctx.mapping and target != PKG:
                    new = relative(pkg_new, ctx.mapping[target])
                    if new != v:
                        a, b = _span(node, starts)
                        q = src[a]
                        if src[a:b] == q + v + q:
                            edits.append((a, b, q + new + q))
    if in_pkg and is_pkg:
        more, warned = _bare_table_edits(tree, src, starts, pkg_old, pkg_new, ctx, relpath)
        edits += more
        if warned:
            warn("bare module names in an __init__, NOT rewritten (check by hand):\n  "
                 + "\n  ".join(warned))
    edits.sort()
    out, pos = [], 0
    for a, b, new in edits:
        if a < pos:
            continue                                # nested (should not happen)
        out.append(_rewrite_dotted(src, ctx, pos, a))
        out.append(new)
        pos = b
    out.append(_rewrite_dotted(src, ctx, pos))
    return "".join(out)


def _fill_entry(col, key, value, quote):
    """``"key": (names...)`` re-filled to the line length, aligned at the opening bracket."""
    opener, closer = {ast.Tuple: "()", ast.List: "[]", ast.Set: "{}"}[type(value)]
    items = [f"{quote}{e.value}{quote}" for e in value.elts]
    if not items:
        return f"{quote}{key}{quote}: {opener}{closer}"
    items = [it + "," for it in items[:-1]] + [
        items[-1] + ("," if opener == "(" and len(items) == 1 else "") + closer]
    head = f"{quote}{key}{quote}: {opener}"
    indent = " " * (col + len(head))
    lines, cur = [], head + items[0]
    for it in items[1:]:
        if col + len(cur) + 1 + len(it) <= LINE_LENGTH - 1:
            cur += " " + it
        else:
            lines.append(cur)
            cur = indent + it
    lines.append(cur)
    return "\n".join(lines)


def _bare_table_edits(tree, src, starts, pkg_old, pkg_new, ctx, relpath):
    """A PEP 562 table of bare module names in an ``__init__``: its edits, and warnings.

    ``{"Spec": "tune", ...}`` (every value a module of the package) or ``{"tune": ("Spec",
    ...), ...}`` (every key one, every value a list of names): those module names are
    re-targeted, still bare (``"studies.tuning"``). A bare module name anywhere else in an
    ``__init__`` is only reported.
    """
    edits, warnings, done = [], [], set()

    def module(node):
        return (isinstance(node, ast.Constant) and isinstance(node.value, str)
                and re.fullmatch(r"[A-Za-z_]\w*(?:\.\w+)*", node.value)
                and f"{pkg_old}.{node.value}" in ctx.mapping)

    def names(node):
        return isinstance(node, (ast.Tuple, ast.List, ast.Set)) and all(
            isinstance(e, ast.Constant) and isinstance(e.value, str) for e in node.elts)

    for node in ast.walk(tree):
        if not isinstance(node, ast.Dict) or len(node.keys) < 2 or None in node.keys:
            continue
        if all(module(v) for v in node.values):
            targets = node.values
        elif all(module(k) for k in node.keys) and all(names(v) for v in node.values):
            targets = node.keys
        else:
            continue
        for k, t in enumerate(targets):
            done.add(id(t))
            new = relative(pkg_new, ctx.mapping[f"{pkg_old}.{t.value}"])
            if new.startswith("..") or new == ".":
                warnings.append(f"{relpath}:{t.lineno}: {t.value!r} leaves the package")
                continue
            a, b = _span(t, starts)
            q = src[a]
            if new[1:] == t.value or src[a:b] != q + t.value + q:
                continue
            if targets is node.keys:
                # a longer key moves its value's continuation lines: re-fill the entry
                value = node.values[k]
                _, end = _span(value, starts)
                if "#" in src[a:end]:
                    warn(f"{relpath}:{t.lineno}: comments in a table entry are dropped")
                col = a - starts[t.lineno - 1]
                edits.append((a, end, _fill_entry(col, new[1:], value, q)))
            else:
                edits.append((a, b, q + new[1:] + q))
    attrs = ctx.attrs.get(pkg_old, set())
    for node in ast.walk(tree):
        if (module(node) and id(node) not in done and node.value not in attrs
                and f"{pkg_old}.{node.value}" in ctx.moved):
            warnings.append(f"{relpath}:{node.lineno}: {node.value!r}")
    return edits, warnings


# --------------------------------------------------------------------------------------
# long lines: re-wrap prose in docstrings and comments that the rewrite made too long
# --------------------------------------------------------------------------------------
def _prose_lines(src):
    """Line numbers (0-based) that are inside a triple-quoted string or a lone comment."""
    prose = {}
    try:
        toks = list(tokenize.generate_tokens(io.StringIO(src).readline))
    except (tokenize.TokenError, SyntaxError):
        return prose
    for t in toks:
        if t.type == tokenize.STRING and t.string.lstrip("rbuRBU").startswith(('"""', "'''")):
            for ln in range(t.start[0], t.end[0] + 1):
                prose[ln - 1] = "doc"
        elif t.type == tokenize.COMMENT and t.line[:t.start[1]].strip() == "":
            prose[t.start[0] - 1] = "comment"
    return prose


def _continues(line, prefix, kind, line_kind):
    """Whether ``line`` is a plain line of the prose paragraph (``prefix``, ``kind``)."""
    body = line[len(prefix):]
    return (line_kind == kind and line.startswith(prefix) and body.strip() != ""
            and not body.startswith(" ") and '"""' not in line and "'''" not in line
            and not re.match(r"(>>>|\.\.\.|\.\. |[=\-+|]{3,}|[-*] |\w+ :|#)", body)
            and not (kind == "comment" and line.strip() == "#"))


def rewrap(src, changed_lines, limit=LINE_LENGTH):
    """Re-wrap docstring/comment lines over ``limit`` that the rewrite touched.

    The overflowing words move to the start of the next line of the same paragraph (same
    indentation, same kind), which is wrapped in turn; at a paragraph's end a new line is
    inserted. Doctest lines, reST directives and tables are never touched: they are
    reported by ruff (E501) instead.
    """
    lines = src.split("\n")
    prose = _prose_lines(src)
    i = 0
    changed = set(changed_lines)
    while i < len(lines):
        line = lines[i]
        if len(line) <= limit or i not in changed or i not in prose:
            i += 1
            continue
        kind = prose[i]
        stripped = line.lstrip()
        indent = line[:len(line) - len(stripped)]
        prefix = indent
        if kind == "comment":
            m = re.match(r"(\s*#+:?\s*)", line)
            prefix = m.group(1)
        body = line[len(prefix):]
        closing = False
        if kind == "doc":
            m = re.match(r'[rRbBuU]?("""|\'\'\')', body)
            if m:
                body = body[m.end():]
            if body.endswith(('"""', "\'\'\'")):
                closing, body = True, body[:-3]
            if (re.match(r"(>>>|\.\.\.|\.\. |[=\-+|]{3,}|\|)", body)
                    or '"""' in body or "\'\'\'" in body):
                i += 1
                continue
        lo = len(line) - len(body) - (3 if closing else 0) + 1
        cut = line.rfind(" ", lo, limit + 1)
        if cut < lo:
            i += 1
            continue
        head, tail = line[:cut].rstrip(), line[cut + 1:].strip()
        nxt = lines[i + 1] if i + 1 < len(lines) else None
        same_para = (nxt is not None and not closing and prose.get(i + 1) == kind and nxt.strip()
                     and nxt.startswith(prefix) and not nxt[len(prefix):].startswith(" ")
                     and not re.match(r"(>>>|\.\.\.|\.\. |[=\-+|]{3,}|[-*] |\w+ :)",
                                      nxt[len(prefix):])
                     and not nxt.strip().startswith(('"""', "'''"))
                     and '"""' not in nxt.rstrip()[:-3] and "'''" not in nxt.rstrip()[:-3]
                     and not (kind == "comment" and nxt.strip() == "#"))
        if not same_para:
            # the paragraph's last line: re-fill the paragraph in as many lines, if it fits
            start = i
            while start > 0 and _continues(lines[start - 1], prefix, kind,
                                           prose.get(start - 1)):
                start -= 1
            if start < i:
                text = " ".join(x[len(prefix):].strip() for x in lines[start:i + 1])
                filled = textwrap.wrap(text, LINE_LENGTH, initial_indent=prefix,
                                       subsequent_indent=prefix, break_long_words=False,
                                       break_on_hyphens=False)
                if len(filled) == i - start + 1 and all(len(x) <= limit for x in filled):
                    lines[start:i + 1] = filled
                    i += 1
                    continue
        lines[i] = head
        if same_para:
            lines[i + 1] = prefix + tail + " " + nxt[len(prefix):]
        else:
            lines.insert(i + 1, prefix + tail)
            prose = {(k + 1 if k > i else k): v for k, v in prose.items()}
            prose[i + 1] = kind
            changed = {(k + 1 if k > i else k) for k in changed}
        changed.add(i + 1)
        i += 1
    return "\n".join(lines)


def _changed_lines(old, new):
    import difflib
    a, b = old.split("\n"), new.split("\n")
    out = set()
    for tag, _i1, _i2, j1, j2 in difflib.SequenceMatcher(None, a, b, autojunk=False).get_opcodes():
        if tag != "equal":
            out.update(range(j1, j2))
    return out


# --------------------------------------------------------------------------------------
# the tree
# --------------------------------------------------------------------------------------
def git(root, *args, check=True):
    p = subprocess.run(["git", "-C", str(root), *args], capture_output=True, text=True)
    if check and p.returncode:
        raise RelayoutError(f"git {' '.join(args)}: {p.stderr.strip()}")
    return p.stdout


def tracked(root):
    return git(root, "ls-files", "-z").split("\0")[:-1]


def scanned(files):
    out = []
    for f in files:
        if f in SELF or f.startswith(SKIP_PREFIX):
            continue
        top = f.split("/", 1)[0]
        if f in SCAN_FILES or (top in SCAN_DIRS and "/" in f and Path(f).suffix in SCAN_EXT):
            if Path(f).suffix == "" and top != ".ci":
                continue
            out.append(f)
    return out


def plan(root, rules):
    """Check the tree and return (py files of the package, map, unruled names)."""
    files = tracked(root)
    py = [f for f in files if f.startswith(PKG + "/") and f.endswith(".py")]
    if not any(f == f"{PKG}/__init__.py" for f in py):
        raise RelayoutError(f"{root} has no tracked {PKG}/__init__.py")
    top = {}
    for f in py:
        parts = Path(f).parts
        name = Path(parts[1]).stem if len(parts) == 2 else parts[1]
        top.setdefault(name, []).append(f)
    # state of every rule: pending (old there), done (new there, old gone), both, absent
    done, conflict = [], []
    for old, new in rules.items():
        new_parts = new.split(".")
        new_exists = (root / PKG / Path(*new_parts).with_suffix(".py")).exists() or (
            root / PKG / Path(*new_parts) / "__init__.py").exists()
        old_exists = f"{PKG}/{old}.py" in py or f"{PKG}/{old}/__init__.py" in py
        if old_exists and new_exists:
            conflict.append(f"{old} -> {new}")
        elif new_exists and not old_exists:
            done.append(f"{old} -> {new}")
    for sub in PACKAGE_DOCS:
        if f"{PKG}/{sub}/__init__.py" in py:
            done.append(f"subpackage {sub}/")
    if done:
        more = f" and {len(done) - 4} more" if len(done) > 4 else ""
        raise RelayoutError("already moved (refusing to run twice): "
                            + ", ".join(done[:4]) + more)
    if conflict:
        raise RelayoutError("old and new both exist: " + ", ".join(conflict))
    unruled = sorted(n for n in top if n not in rules and n not in KEEP)
    # a new subpackage must not meet a top-level *module* of that name that stays
    for sub in sorted({t.split(".")[0] for o, t in rules.items() if o in top and "." in t}):
        if f"{PKG}/{sub}.py" in py and sub not in rules:
            raise RelayoutError(f"the new subpackage {sub}/ would meet {PKG}/{sub}.py, which "
                                "has no rule (--map)")
    return files, py, build_map(py, rules), unruled


def run(root, rules, *, dry_run=False, ruff=True, allow_dirty=False):
    root = Path(root).resolve()
    if not allow_dirty and git(root, "status", "--porcelain", "--untracked-files=no").strip():
        raise RelayoutError("the working tree has uncommitted changes (--allow-dirty)")
    untracked = [f for f in git(root, "ls-files", "--others", "--exclude-standard", "-z",
                                "--", PKG, "tests").split("\0") if f.endswith(".py")]
    if untracked and not allow_dirty:
        raise RelayoutError("untracked Python files would be left behind (git add them or "
                            "--allow-dirty): " + ", ".join(untracked))
    files, py, mapping, unruled = plan(root, rules)
    packages = {module_name(f)[0] for f in py if f.endswith("__init__.py")}
    attrs = {module_name(f)[0]: bound_attributes((root / f).read_text(encoding="utf-8"))
             for f in py if f.endswith("__init__.py")}
    ctx = Context(mapping, packages, attrs)
    moved_files = {f: new_path(f, mapping) for f in py if new_path(f, mapping) != f}

    print("relayout: old module -> new module")
    shown = set()
    for f in py:
        old, _ = module_name(f)
        top = ".".join(old.split(".")[:2])
        if top in shown:
            continue
        shown.add(top)
        new = mapping[top]
        print(f"  {top:<36} {'-> ' + new if new != top else '(stays)'}")
    if unruled:
        bar = "!" * 88
        print(f"{bar}\nrelayout: NO RULE for these top-level modules (they stay where they "
              f"are; add one with --map NAME=sub.module):\n  " + "\n  ".join(unruled)
              + f"\n{bar}", file=sys.stderr)
    shadow = shadowing_static(root, py, mapping, attrs)
    if shadow:
        raise RelayoutError("the new layout would shadow modules: " + "; ".join(shadow))

    texts = {}
    for f in scanned(files):
        path = root / f
        if not path.is_file():
            continue
        old = path.read_text(encoding="utf-8")
        new = rewrite_source(old, ctx, f)
        if f.endswith(".py"):
            new = rewrap(new, _changed_lines(old, new))
        if new != old:
            texts[f] = new
    if dry_run:
        print(f"relayout: dry run: {len(moved_files)} files would move, "
              f"{len(texts)} files would be rewritten")
        for f in sorted(texts):
            print(f"  rewrite {f}" + (f" -> {moved_files[f]}" if f in moved_files else ""))
        return 0

    # move (git mv), then write the new texts at the new paths
    new_pkgs = sorted({Path(n).parts[1] for n in moved_files.values()
                       if len(Path(n).parts) > 2} - {Path(f).parts[1] for f in py
                                                    if len(Path(f).parts) > 2})
    for sub in new_pkgs:
        (root / PKG / sub).mkdir(exist_ok=True)
    for old, new in moved_files.items():
        (root / new).parent.mkdir(parents=True, exist_ok=True)
        git(root, "mv", old, new)
    written = []
    for f, text in texts.items():
        dest = moved_files.get(f, f)
        (root / dest).write_text(text, encoding="utf-8")
        written.append(dest)
    for sub in new_pkgs:
        init = root / PKG / sub / "__init__.py"
        if not init.exists():
            doc = PACKAGE_DOCS.get(sub)
            if doc is None:
                warn(f"no docstring for the new subpackage {sub}/ (PACKAGE_DOCS)")
                doc = f"The {sub} subpackage of {PKG}."
            body = textwrap.fill(doc, LINE_LENGTH, initial_indent='"""',
                                 break_on_hyphens=False, break_long_words=False)
            one = len(body) + 3 <= LINE_LENGTH and "\n" not in body
            init.write_text(f'{body}"""\n' if one else f'{body}\n"""\n', encoding="utf-8")
            written.append(str(init.relative_to(root)))
    # old package directories left empty (renamed packages)
    for old in moved_files:
        d = (root / old).parent
        while d != root / PKG and d.exists() and not any(
                p for p in d.iterdir() if p.name != "__pycache__"):
            shutil.rmtree(d)
            d = d.parent
    pyw = sorted(w for w in written if w.endswith(".py"))
    if ruff and pyw:
        exe = shutil.which("ruff")
        if exe is None:
            warn("ruff not found: import blocks are not re-sorted (ruff check --fix "
                 "--select I)")
        else:
            subprocess.run([exe, "check", "--fix", "--select", "I", "--quiet", *pyw],
                           cwd=root, check=False)
            long = subprocess.run([exe, "check", "--select", "E501", "--output-format",
                                   "concise", "--quiet", *pyw], cwd=root, check=False,
                                  capture_output=True, text=True).stdout.strip()
            if long:
                warn("lines over the limit the rewrite could not wrap (code, not prose): "
                     "fix by hand\n" + long)
    git(root, "add", "--", *sorted(set(written)))
    print(f"relayout: moved {len(moved_files)} files, rewrote {len(texts)}, added "
          f"{len(new_pkgs)} subpackages ({', '.join(new_pkgs)}); staged, not committed")
    leftovers = leftover_references(root, mapping)
    if leftovers:
        warn("references to old module paths left (check by hand):\n  "
             + "\n  ".join(leftovers))
    if unruled:
        warn("modules without a rule stayed at the top: " + ", ".join(unruled))
    return 0


def shadowing_static(root, py, mapping, attrs):
    """Packages of the new layout that would bind a name that is also a submodule's name."""
    new_children = {}
    for f in py:
        new = mapping[module_name(f)[0]]
        if "." in new:
            parent, leaf = new.rsplit(".", 1)
            new_children.setdefault(parent, set()).add(leaf)
    old_of = {n: o for o, n in mapping.items()}
    bad = []
    for pkg, children in sorted(new_children.items()):
        bound = attrs.get(old_of.get(pkg, ""), set())
        if pkg == PKG:
            bound = attrs.get(PKG, set())
        clash = sorted(children & bound)
        if clash:
            bad.append(f"{pkg}: {', '.join(clash)}")
    return bad


def module_names(root):
    """Module -> source path of the tree as it is now."""
    out = {}
    for p in sorted((root / PKG).rglob("*.py")):
        if "__pycache__" in p.parts:
            continue
        out[module_name(p.relative_to(root).as_posix())[0]] = p
    return out


def _defined(path):
    """Names a module defines or imports at module level (also under ``if``/``try``)."""
    src = path.read_text(encoding="utf-8")
    try:
        tree = ast.parse(src)
    except SyntaxError:
        return set()
    names = bound_attributes(src)
    for node in tree.body:
        for sub in ast.walk(node) if isinstance(node, (ast.If, ast.Try)) else [node]:
            if isinstance(sub, ast.Import):
                names.update((a.asname or a.name).split(".")[0] for a in sub.names)
            elif isinstance(sub, ast.ImportFrom):
                names.update(a.asname or a.name for a in sub.names)
            elif isinstance(sub, (ast.FunctionDef, ast.AsyncFunctionDef, ast.ClassDef)):
                names.add(sub.name)
    return names


def leftover_references(root, mapping):
    """``piezo_control.a.b`` references of the scanned files that do not resolve now.

    A reference resolves if its longest prefix that is a module of the new tree defines (or
    imports) the next name. Only references into moved or new modules are reported (not,
    e.g., the file-format tag ``"piezo_control.stage_model"``).
    """
    mods = module_names(root)
    old_moved = {o for o, n in mapping.items() if o != n}
    touched = {n for o, n in mapping.items() if o != n}
    touched |= {".".join(n.split(".")[:2]) for n in touched}
    defined = {}
    pat = re.compile(r"(?<![\w.])" + re.escape(PKG) + r"(?:\.[A-Za-z_]\w*)+")
    out = []
    for f in scanned(tracked(root)):
        p = root / f
        if not p.is_file():
            continue
        for n, line in enumerate(p.read_text(encoding="utf-8").splitlines(), 1):
            for m in pat.finditer(line):
                parts = m.group(0).split(".")
                i = len(parts)
                while i > 1 and ".".join(parts[:i]) not in mods:
                    i -= 1
                if i == len(parts):
                    continue
                prefix, name = ".".join(parts[:i]), parts[i]
                if prefix not in defined:
                    defined[prefix] = _defined(mods[prefix]) if prefix in mods else set()
                if name in defined[prefix]:
                    continue
                if f"{prefix}.{name}" in old_moved or prefix in touched:
                    out.append(f"{f}:{n}: {m.group(0)}  ({line.strip()[:60]})")
    return out


CHECK_CODE = r"""
import importlib, inspect, pkgutil, sys
import piezo_control as pc
bad, failed = [], []
def walk(pkg):
    for info in pkgutil.iter_modules(pkg.__path__):
        if info.name == "__main__":
            continue
        name = f"{pkg.__name__}.{info.name}"
        try:
            mod = importlib.import_module(name)
        except ImportError as exc:          # an optional backend (numba)
            failed.append(f"{name}: {exc}")
            continue
        obj = getattr(pkg, info.name, None)
        if obj is not mod:
            bad.append(f"{pkg.__name__}.{info.name} is {type(obj).__name__}, not the module")
        if info.ispkg:
            walk(mod)
walk(pc)
missing = [n for n in pc.__all__ if not hasattr(pc, n)]
for line in failed:
    print("not importable (optional?):", line)
for line in bad:
    print("SHADOWED:", line)
for n in missing:
    print("MISSING from piezo_control:", n)
sys.exit(1 if bad or missing else 0)
"""


def check(root):
    """After the move: no module shadowed by a name, every public name importable."""
    root = Path(root).resolve()
    env = dict(__import__("os").environ, PYTHONPATH=str(root))
    p = subprocess.run([sys.executable, "-c", CHECK_CODE], cwd=root, env=env)
    mapping = {f"{PKG}.{o}": f"{PKG}.{n}" for o, n in RULES.items()}
    leftovers = leftover_references(root, mapping)
    for line in leftovers:
        print("unresolved (a prefix or a prose mention? check by hand):", line)
    print("relayout: check", "passed" if p.returncode == 0 else "FAILED")
    return p.returncode


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--root", default=Path(__file__).resolve().parents[1], type=Path,
                    help="the repository (default: the one holding this script)")
    ap.add_argument("--dry-run", action="store_true", help="print the plan, change nothing")
    ap.add_argument("--check", action="store_true",
                    help="only check an already moved tree (imports, shadowing)")
    ap.add_argument("--no-ruff", action="store_true", help="do not re-sort imports with ruff")
    ap.add_argument("--allow-dirty", action="store_true")
    ap.add_argument("--map", action="append", default=[], metavar="OLD=NEW",
                    help="an extra rule, e.g. assess=analysis.assess (repeatable)")
    args = ap.parse_args(argv)
    if args.check:
        return check(args.root)
    rules = dict(RULES)
    for item in args.map:
        old, sep, new = item.partition("=")
        if not sep or not old.isidentifier() or not all(p.isidentifier()
                                                        for p in new.split(".")):
            raise RelayoutError(f"--map {item!r}: expected NAME=sub.module")
        rules[old] = new
    return run(args.root, rules, dry_run=args.dry_run, ruff=not args.no_ruff,
               allow_dirty=args.allow_dirty)


if __name__ == "__main__":
    sys.exit(main())
