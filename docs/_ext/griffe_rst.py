"""A griffe extension: the reStructuredText of optformation's docstrings, as Markdown.

The package's docstrings are NumPy style (which mkdocstrings-python parses
with ``docstring_style: numpy``) written with Sphinx markup.  Before
mkdocstrings renders them, this extension rewrites, in every docstring of the
package:

- ``:func:`x```, ``:class:``, ``:meth:``, ``:attr:``, ``:data:``, ``:mod:``,
  ``:exc:``, ``:obj:`` (with ``~`` and ``title <target>`` forms, and a leading
  ``.`` for a relative name) into an autorefs cross-reference
  ``[`x()`][optformation.full.path]``.  The name is resolved as Sphinx would:
  in the scope of the object and its parents (imported names followed to
  their definition), then as a dotted path from the scope, then as an
  absolute path, then as a member of a class of the current module.  A name
  that resolves to a public object becomes a required reference (so a page
  missing from the site fails ``mkdocs build --strict``); a name that
  resolves to a private one (a component starting with ``_``) or to another
  package (numpy, scipy, ...) becomes plain code; a name that resolves to
  nothing in optformation is a broken reference: a warning, which fails the
  strict build (in the docstrings of public objects: private ones are not
  rendered).
- ``:math:`x``` into ``\\(x\\)`` and a ``.. math::`` directive into a
  ``$$ ... $$`` block (rendered by pymdownx.arithmatex and MathJax).
- ``.. code-block:: lang`` into a fenced block, a paragraph ending in ``::``
  followed by an indented block into a colon and a fenced block, RST simple
  tables (``===  ===``) into Markdown tables, ``.. [1] text`` citations into a
  list and ``[1]_`` citation references into ``[1]``.

It only reads and rewrites docstrings in memory; no source file changes.
"""

from __future__ import annotations

import ast
import builtins
import logging
import re
from pathlib import Path
from typing import Any

import griffe

_logger = logging.getLogger("mkdocs.plugins.optformation.griffe_rst")

PACKAGE = "optformation"

#: roots of names that are not optformation's: rendered as code, never linked
EXTERNAL = {
    "numpy", "np", "scipy", "networkx", "nx", "cvxpy", "cp", "clarabel", "casadi", "ca", "matplotlib", "plt",
    "dask", "distributed", "pyarrow", "tqdm", "os", "sys", "math", "pathlib", "dataclasses", "typing", "abc",
    "warnings", "argparse", "json", "tomllib", "collections", "functools", "itertools", "contextlib",
    "concurrent", "multiprocessing", "subprocess", "shutil", "tempfile", "hashlib", "numba", "pytest",
    "hypothesis", "ot", "nbclient", "difflib", "signal", "time", "io", "enum", "importlib", "builtins",
    "logging", "random", "re", "string", "threading", "types", "inspect", "copy", "pickle", "textwrap",
}
BUILTINS = set(dir(builtins))

_XREF = re.compile(r":(?:py:)?(func|class|meth|attr|data|mod|exc|obj|const|math):`([^`]+)`")
_MATH_DIRECTIVE = re.compile(r"^(?P<ind>[ \t]*)\.\. math::[ \t]*(?P<rest>.*)$")
_CODE_DIRECTIVE = re.compile(r"^(?P<ind>[ \t]*)\.\. (?:code-block|code|sourcecode)::[ \t]*(?P<lang>\S*)[ \t]*$")
_CITATION = re.compile(r"^(?P<ind>[ \t]*)\.\. \[(?P<label>[^\]]+)\][ \t]+(?P<text>.*)$")
_CITE_REF = re.compile(r"\[(\d+|#\w*|\*)\]_")
_TABLE_RULE = re.compile(r"^[ \t]*=+( +=+)+[ \t]*$")


def _indent(line: str) -> int:
    return len(line) - len(line.lstrip(" \t"))


def _block(lines: list[str], start: int, base: int) -> tuple[list[str], int]:
    """The lines from ``start`` indented deeper than ``base`` (blank lines inside kept), and the next index."""
    out: list[str] = []
    i = start
    while i < len(lines) and (not lines[i].strip() or _indent(lines[i]) > base):
        out.append(lines[i])
        i += 1
    while out and not out[-1].strip():
        out.pop()
        i -= 1
    return out, i


def _dedent(block: list[str]) -> list[str]:
    widths = [_indent(x) for x in block if x.strip()]
    cut = min(widths) if widths else 0
    return [x[cut:] if x.strip() else "" for x in block]


_SECTION = re.compile(r"^(?P<title>[A-Z][A-Za-z ]+)\n-{3,}[ \t]*$", re.M)


def _module_parameters(text: str) -> str:
    """A module's "Parameters" section (a task kind's options, say) as a definition list.

    A module has no signature, so mkdocstrings' NumPy parser would warn about
    every entry and read the prose after the section as more entries.  An
    entry is an unindented name followed by indented lines; the section ends
    at the first unindented line that is not an entry.
    """
    m = re.search(r"^Parameters\n-{3,}[ \t]*\n", text, re.M)
    if not m:
        return text
    lines = text[m.end():].split("\n")
    out = ["**Parameters**", ""]
    i = 0
    while i < len(lines):
        line = lines[i]
        if not line.strip():
            i += 1
            continue
        if _indent(line) == 0 and i + 1 < len(lines) and lines[i + 1].strip() and _indent(lines[i + 1]) > 0:
            name, _, typ = line.partition(" : ")
            out.append(f"`{name.strip()}`" + (f" ({typ.strip()})" if typ.strip() else ""))
            body, i = _block(lines, i + 1, 0)
            body = _dedent(body)
            out.append(":   " + body[0])
            out += [("    " + b) if b else "" for b in body[1:]]
            out.append("")
            continue
        break
    return text[: m.start()] + "\n".join(out) + "\n" + "\n".join(lines[i:])


#: NumPy sections whose body is a list of ``name : type`` items (parsed by griffe, left alone here)
_ITEM_SECTIONS = {"parameters", "other parameters", "returns", "yields", "receives", "raises", "warns",
                  "attributes", "methods", "functions", "classes", "modules", "args", "arguments"}
_LIST_ITEM = re.compile(r"^([-*+]|\d+[.)]|#\.)\s")


def _definition_lists(text: str) -> str:
    """RST definition lists (a term line, its definition indented below) -> Markdown ``def_list``.

    Only unindented terms outside the NumPy item sections (whose ``name : type`` entries
    griffe parses); the definition's lines are re-indented by four spaces after ``:   ``.
    """
    lines = text.split("\n")
    out: list[str] = []
    section = ""
    i = 0
    while i < len(lines):
        line = lines[i]
        nxt = lines[i + 1] if i + 1 < len(lines) else ""
        if line.strip() and re.fullmatch(r"-{3,}\s*", nxt):
            section = line.strip().lower()
            out += [line, nxt]
            i += 2
            continue
        is_term = (
            section not in _ITEM_SECTIONS
            and line.strip() and _indent(line) == 0
            and (i == 0 or not lines[i - 1].strip())
            and nxt.strip() and _indent(nxt) > 0
            and not line.rstrip().endswith("::") and not line.startswith((".. ", ">>>"))
            and not _LIST_ITEM.match(line)
        )
        if not is_term:
            out.append(line)
            i += 1
            continue
        body, i = _block(lines, i + 1, 0)
        body = _dedent(body)
        out += [line, ":   " + body[0]] + [("    " + b) if b else "" for b in body[1:]]
    return "\n".join(out)


def _convert_blocks(text: str) -> str:
    """Directives, literal blocks and doctest blocks (line by line)."""
    lines = text.splitlines()
    out: list[str] = []
    i = 0
    fenced = False
    while i < len(lines):
        line = lines[i]
        if line.lstrip().startswith("```"):
            fenced = not fenced
        if fenced:
            out.append(line)
            i += 1
            continue
        if line.lstrip().startswith(">>> ") or line.strip() == ">>>":
            ind = " " * _indent(line)
            j = i
            while j < len(lines) and lines[j].strip():
                j += 1
            out += ["", ind + "```pycon"] + lines[i:j] + [ind + "```"]
            i = j
            continue
        m = _MATH_DIRECTIVE.match(line)
        if m:
            ind = m.group("ind")
            body, i = _block(lines, i + 1, len(ind))
            body = ([m.group("rest")] if m.group("rest").strip() else []) + _dedent(body)
            # one display per blank-separated equation, as Sphinx does
            groups: list[list[str]] = [[]]
            for b in body:
                if b.strip():
                    groups[-1].append(b)
                elif groups[-1]:
                    groups.append([])
            for eq in (g for g in groups if g):
                out += ["", ind + "$$"] + [ind + b for b in eq] + [ind + "$$", ""]
            continue
        m = _CODE_DIRECTIVE.match(line)
        if m:
            ind = m.group("ind")
            body, i = _block(lines, i + 1, len(ind))
            body = _dedent(body)
            while body and not body[0].strip():
                body.pop(0)
            out += ["", ind + "```" + m.group("lang")] + [ind + b if b else "" for b in body] + [ind + "```", ""]
            continue
        m = _CITATION.match(line)
        if m:
            ind = m.group("ind")
            body, i = _block(lines, i + 1, len(ind))
            text_lines = [m.group("text")] + [b.strip() for b in body if b.strip()]
            out.append(f"{ind}- [{m.group('label')}] " + " ".join(text_lines))
            continue
        if _TABLE_RULE.match(line) and i + 1 < len(lines):
            table, i = _simple_table(lines, i)
            out += table
            continue
        if line.rstrip().endswith("::") and not line.strip().startswith(".."):
            # a literal block follows (after a blank line, indented deeper)
            j = i + 1
            while j < len(lines) and not lines[j].strip():
                j += 1
            if j > i + 1 and j < len(lines) and _indent(lines[j]) > _indent(line):
                stripped = line.rstrip()[:-2].rstrip()
                if stripped.strip():
                    out.append(stripped + ":")
                ind = " " * _indent(line)
                body, i = _block(lines, j, _indent(line))
                out += ["", ind + "```"] + [ind + b if b else "" for b in _dedent(body)] + [ind + "```"]
                continue
        out.append(line)
        i += 1
    result = "\n".join(out)
    return result


def _simple_table(lines: list[str], i: int) -> tuple[list[str], int]:
    """An RST simple table starting at its top rule ``lines[i]`` -> Markdown table lines, next index."""
    rule = lines[i]
    ind = " " * _indent(rule)
    # column spans from the rule
    spans = [(m.start(), m.end()) for m in re.finditer(r"=+", rule)]
    rows: list[list[str]] = []
    header: list[str] | None = None
    j = i + 1
    while j < len(lines):
        ln = lines[j]
        if _TABLE_RULE.match(ln):
            j += 1
            nxt = lines[j] if j < len(lines) else ""
            if header is None and len(rows) == 1 and nxt.strip() and not _TABLE_RULE.match(nxt):
                header, rows = rows[0], []  # the rule under a header row; the body follows
                continue
            break
        if not ln.strip():
            j += 1
            continue
        cuts = [0]
        for s, _e in spans[1:]:
            c = max(s, cuts[-1])
            while 0 < c < len(ln) and not ln[c - 1].isspace():
                c += 1  # text that runs over the column margin stays in its cell
            cuts.append(c)
        cells = [ln[a:b].strip() for a, b in zip(cuts, cuts[1:] + [len(ln)])]
        if not cells[0] and rows:  # continuation line of the first column
            rows[-1] = [(a + " " + b).strip() for a, b in zip(rows[-1], cells)]
        else:
            rows.append(cells)
        j += 1
    if header is None:
        header = [""] * len(spans)
    md = ["", ind + "| " + " | ".join(header) + " |", ind + "|" + " --- |" * len(spans)]
    md += [ind + "| " + " | ".join(c.replace("|", r"\|") for c in r) + " |" for r in rows]
    md.append("")
    return md, j


def _moved_table(node: ast.AST) -> dict[str, str]:
    """The literal table of a ``moved(__name__, TABLE)`` call: a dict of strings, a comprehension
    ``{name: "new.module:" + name for name in (...)}``, or ``{**a, **b}`` of those."""
    table: dict[str, str] = {}
    if isinstance(node, ast.Dict):
        for k, v in zip(node.keys, node.values):
            if k is None:
                table.update(_moved_table(v))
            elif isinstance(k, ast.Constant) and isinstance(v, ast.Constant):
                table[str(k.value)] = str(v.value)
    elif isinstance(node, ast.DictComp) and isinstance(node.value, ast.BinOp):
        prefix, gen = node.value.left, node.generators[0]
        if isinstance(prefix, ast.Constant) and isinstance(gen.iter, (ast.Tuple, ast.List)):
            for elt in gen.iter.elts:
                if isinstance(elt, ast.Constant):
                    table[str(elt.value)] = str(prefix.value) + str(elt.value)
    return table


_ROLE_KINDS = {"func": ("function",), "meth": ("function",), "class": ("class",), "exc": ("class",),
               "attr": ("attribute",), "data": ("attribute",), "const": ("attribute",), "mod": ("module",)}


class RstToMarkdown(griffe.Extension):
    """Rewrite the Sphinx markup of every docstring of the package into Markdown (see the module docstring)."""

    def __init__(self, package: str = PACKAGE, warn_unresolved: bool = True) -> None:
        super().__init__()
        self.package = package
        self.warn_unresolved = warn_unresolved
        self._pkg: griffe.Module | None = None
        self._moved_cache: dict[str, dict[str, str]] = {}
        self._name_index: dict[str, list[str]] | None = None

    # -- resolution -------------------------------------------------------
    def _lookup(self, path: str) -> Any | None:
        """The object at an absolute dotted ``path`` of the package, aliases followed, or None."""
        if self._pkg is None or not (path == self.package or path.startswith(self.package + ".")):
            return None
        obj: Any = self._pkg
        for part in path.split(".")[1:]:
            try:
                obj = obj.members[part]
            except (KeyError, AttributeError):
                return None
            if obj.is_alias:
                try:
                    obj = obj.final_target
                except Exception:
                    return None
        return obj

    def _kind(self, path: str) -> str:
        obj = self._lookup(path)
        return obj.kind.value if obj is not None else ""

    def _resolve(self, name: str, scope: Any, role: str = "") -> tuple[str, str | None]:
        """``(kind, path)``: kind "internal" (path set), "external" or "broken"."""
        name = name.strip().lstrip("~").rstrip("()")
        if name.startswith("."):
            # relative to the module (and then its parents), as Sphinx does
            mod = scope if scope.is_module else scope.module
            base = mod.path
            while base:
                obj = self._lookup(base + name)
                if obj is not None:
                    return "internal", obj.path
                base = base.rpartition(".")[0]
            return "broken", None
        head, _, tail = name.partition(".")
        if head in EXTERNAL or (not tail and head in BUILTINS):
            return "external", None
        # the first component in the scope of the object and its parents
        try:
            target = scope.resolve(head)
        except Exception:
            target = None
        if target is not None:
            if not (target == self.package or target.startswith(self.package + ".")):
                return "external", None
            obj = self._lookup(target + ("." + tail if tail else ""))
            if obj is not None:
                return "internal", obj.path
        obj = self._lookup(name)
        if obj is not None:
            return "internal", obj.path
        obj = self._lookup(self.package + "." + name)
        if obj is not None:
            return "internal", obj.path
        # a moved name (``__getattr__ = moved(__name__, {...})``) of the scope's module or of a named module
        mod = scope if scope.is_module else scope.module
        candidates = [(mod.path, name)]
        parts = name.split(".")
        candidates += [(".".join(parts[:k]), ".".join(parts[k:])) for k in range(len(parts) - 1, 0, -1)]
        for mpath, rest in candidates:
            first, _, more = rest.partition(".")
            new = self._moved(mpath).get(first)
            if new is not None:
                obj = self._lookup(new.replace(":", ".") + ("." + more if more else ""))
                if obj is not None:
                    return "internal", obj.path
        # a name defined once in the whole package (``Class.member`` by its class)
        hits = self._index().get(head, [])
        if len(hits) > 1 and not tail and role in _ROLE_KINDS:
            hits = [h for h in hits if self._kind(h) in _ROLE_KINDS[role]]
        if len(hits) == 1:
            obj = self._lookup(hits[0] + ("." + tail if tail else ""))
            if obj is not None:
                return "internal", obj.path
        # a method or attribute named without its class: one class of the module has it
        mod = scope if scope.is_module else scope.module
        hits = []
        for member in mod.members.values():
            if member.is_alias or not member.is_class:
                continue
            if head in member.all_members:
                obj = self._lookup(member.path + "." + name)
                if obj is not None:
                    hits.append(obj.path)
        if len(set(hits)) == 1:
            return "internal", hits[0]
        if head in EXTERNAL:
            return "external", None
        return "broken", None

    def _moved(self, module_path: str) -> dict[str, str]:
        """The moved-names table of a module: old name -> "new.module:new"."""
        if module_path in self._moved_cache:
            return self._moved_cache[module_path]
        table: dict[str, str] = {}
        mod = self._lookup(module_path)
        path = getattr(mod, "filepath", None) if mod is not None and getattr(mod, "is_module", False) else None
        if path is not None:
            try:
                tree = ast.parse(Path(path).read_text(encoding="utf-8"))
            except (OSError, SyntaxError):
                tree = None
            for node in ast.walk(tree) if tree is not None else ():
                if not (isinstance(node, ast.Call) and getattr(node.func, "id", None) == "moved" and len(node.args) > 1):
                    continue
                table.update(_moved_table(node.args[1]))
        self._moved_cache[module_path] = table
        return table

    def _index(self) -> dict[str, list[str]]:
        """Every name defined in the package (not imported) -> the paths that define it."""
        if self._name_index is None:
            index: dict[str, list[str]] = {}

            def walk(obj: Any) -> None:
                for member in obj.members.values():
                    if member.is_alias:
                        continue
                    if not any(p.startswith("_") for p in member.path.split(".")[1:]):
                        index.setdefault(member.name, []).append(member.path)
                    walk(member)

            if self._pkg is not None:
                walk(self._pkg)
            self._name_index = index
        return self._name_index

    def _xref(self, role: str, text: str, scope: Any, where: str) -> str:
        if role == "math":
            return r"\(" + text + r"\)"
        title = None
        m = re.match(r"^(.*?)\s*<([^<>]+)>$", text, re.S)
        if m:
            title, text = m.group(1), m.group(2)
        target = text.strip()
        shown = title
        if shown is None:
            bare = target.lstrip("~")
            shown = bare.rpartition(".")[2] if target.startswith("~") else bare.lstrip(".")
            if role in ("func", "meth") and not shown.endswith(")"):
                shown += "()"
        kind, path = self._resolve(target, scope, role)
        code = f"`{shown}`"
        if kind == "internal":
            assert path is not None
            if any(part.startswith("_") for part in path.split(".")):
                return code  # a private object: not rendered, so not linked
            return f"[{code}][{path}]"
        if kind == "broken" and self.warn_unresolved and not any(p.startswith("_") for p in where.split(".")):
            # (a private object's docstring is not rendered: its references are not the site's concern)
            _logger.warning("%s: :%s:`%s` does not resolve to an object of %s", where, role, text, self.package)
        return code

    # -- rewriting --------------------------------------------------------
    def convert(self, text: str, scope: Any) -> str:
        if scope.is_module:
            text = _module_parameters(text)
        text = _convert_blocks(_definition_lists(text))
        text = _CITE_REF.sub(lambda m: f"[{m.group(1)}]", text)
        where = scope.path
        return _XREF.sub(lambda m: self._xref(m.group(1), m.group(2), scope, where), text)

    def _walk(self, obj: Any, seen: set[int]) -> None:
        if id(obj) in seen:
            return
        seen.add(id(obj))
        if obj.docstring is not None:
            new = self.convert(obj.docstring.value, obj)
            if new != obj.docstring.value:
                obj.docstring.value = new
                obj.docstring.__dict__.pop("parsed", None)
        for member in list(obj.members.values()):
            if not member.is_alias:
                self._walk(member, seen)

    def on_package(self, *, pkg: griffe.Module, **kwargs: Any) -> None:
        if pkg.name != self.package:
            return
        self._pkg = pkg
        self._walk(pkg, set())
