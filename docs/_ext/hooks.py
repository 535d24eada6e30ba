"""MkDocs hooks of the optformation site (``hooks:`` in ``mkdocs.yml``).

What the site shows about the code is read from the code at build time, so it
cannot drift from it:

- ``on_files``: one API page per public module of the package (found on disk:
  no path component starting with ``_``, no deprecated alias module), each
  ``::: module`` for mkdocstrings; and the notebooks of the checkout's
  ``notebooks/`` (the same files the test suite executes) as
  ``notebooks/*.ipynb`` pages for mkdocs-jupyter.
- ``on_nav``: those pages under "API reference" (grouped by the layers of
  DEVELOPERS.md) and "Notebooks".
- ``on_page_markdown``: the markers ``<!-- optformation:NAME -->`` in a page
  expand into generated Markdown: ``commands`` (the ``--help`` of every
  sub-command of ``optformation.cli.COMMANDS``), ``params`` (the ``[method]``
  keys of every method with their defaults and meanings, from
  ``optformation.params``), ``thesis-notes`` (every "Thesis note:" of the
  docstrings, linked to its object), ``api-modules`` (the table of API
  pages) and ``facade`` (the names of ``optformation.__all__`` linked to their
  definitions).  An unknown marker is an error.
"""

from __future__ import annotations

import ast
import contextlib
import dataclasses
import io
import logging
import os
import re
import sys
import textwrap
from functools import lru_cache
from pathlib import Path

from mkdocs.plugins import event_priority
from mkdocs.structure.files import File, Files, InclusionLevel
from mkdocs.structure.nav import Navigation, Section, _add_parent_links, _add_previous_and_next_links, _get_by_type
from mkdocs.structure.pages import Page

ROOT = Path(__file__).resolve().parents[2]
PACKAGE = "optformation"
log = logging.getLogger("mkdocs.hooks.optformation")

if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

# API sections, in the order of the layers of DEVELOPERS.md: (title, module-name prefixes)
API_GROUPS: list[tuple[str, tuple[str, ...]]] = [
    ("Package", ("optformation",)),
    ("Foundations", ("errors", "params", "registry")),
    ("Geometry", ("geometry", "separation", "tangency", "proximity", "kinematics", "neighbourhood")),
    ("Mapping", ("assignment", "mapping_compare")),
    ("Control", ("control",)),
    ("Runs of one kind", ("simulation", "reconfiguration", "navigation")),
    ("Thesis baselines", ("thesis",)),
    ("Problem files", ("problem",)),
    ("Drivers and sweeps", ("runs", "sweep")),
    ("Front-ends", ("commands", "cli", "plotting", "progress")),
]
OTHER_GROUP = "Other modules"

_MARKER = re.compile(r"<!--\s*optformation:([\w-]+)\s*-->")


# ---------------------------------------------------------------------------
# the package's modules (read from disk; nothing imported)
# ---------------------------------------------------------------------------

def _module_doc(path: Path) -> str:
    try:
        return ast.get_docstring(ast.parse(path.read_text(encoding="utf-8"))) or ""
    except SyntaxError:
        return ""


@lru_cache(maxsize=1)
def public_modules() -> tuple[tuple[str, str], ...]:
    """``(dotted name, first docstring line)`` of every public, non-deprecated module of the package."""
    out = []
    base = ROOT / PACKAGE
    for path in sorted(base.rglob("*.py")):
        rel = path.relative_to(ROOT).with_suffix("")
        parts = list(rel.parts)
        if parts[-1] == "__init__":
            parts = parts[:-1]
        if any(p.startswith("_") for p in parts) or "__pycache__" in rel.parts:
            continue
        if any(not (ROOT / Path(*rel.parts[:k]) / "__init__.py").is_file() for k in range(1, len(rel.parts))):
            continue  # not inside a package (package data such as optformation/data/)
        doc = _module_doc(path)
        if doc.startswith("Deprecated"):
            continue
        out.append((".".join(parts), doc.strip().splitlines()[0] if doc.strip() else ""))
    return tuple(out)


def _group_of(module: str) -> str:
    short = module.removeprefix(PACKAGE + ".") if module != PACKAGE else PACKAGE
    head = short.split(".")[0]
    for title, prefixes in API_GROUPS:
        if head in prefixes:
            return title
    return OTHER_GROUP


def _api_uri(module: str) -> str:
    return f"api/{module}.md"


def _api_page(module: str) -> str:
    if module == PACKAGE:
        return ("::: optformation\n    options:\n      members: false\n\n"
                "## The names of the package\n\n<!-- optformation:facade -->\n")
    return f"::: {module}\n"


# ---------------------------------------------------------------------------
# files and nav
# ---------------------------------------------------------------------------

@event_priority(50)  # before mkdocs-jupyter's on_files, which must see the notebooks
def on_files(files: Files, config) -> Files:
    for module, _ in public_modules():
        files.append(File.generated(config, _api_uri(module), content=_api_page(module),
                                    inclusion=InclusionLevel.NOT_IN_NAV))
    for nb in sorted((ROOT / "notebooks").glob("*.ipynb")):
        # a real File rooted at the checkout (mkdocs-jupyter's wrapper reads abs_src_path from src_dir)
        files.append(File(f"notebooks/{nb.name}", src_dir=str(ROOT), dest_dir=config.site_dir,
                          use_directory_urls=config.use_directory_urls, inclusion=InclusionLevel.NOT_IN_NAV))
    return files


def _page(file: File, title: str | None, config) -> Page:
    return file.page if file.page is not None else Page(title, file, config)


def _replace(items: list, src_uri: str, make) -> bool:
    for k, item in enumerate(items):
        if isinstance(item, Page) and item.file.src_uri == src_uri:
            items[k] = make(item)
            return True
        if isinstance(item, Section) and _replace(item.children, src_uri, make):
            return True
    return False


def on_nav(nav: Navigation, config, files: Files) -> Navigation:
    def api_section(index: Page) -> Section:
        groups: dict[str, list[Page]] = {}
        for module, _ in public_modules():
            page = _page(files.get_file_from_path(_api_uri(module)), module.removeprefix(PACKAGE + "."), config)
            page.title = module.removeprefix(PACKAGE + ".") if module != PACKAGE else PACKAGE
            groups.setdefault(_group_of(module), []).append(page)
        order = [t for t, _ in API_GROUPS] + [OTHER_GROUP]
        children = [index] + [Section(t, groups[t]) for t in order if t in groups]
        return Section(index.title or "API reference", children)

    def notebook_section(index: Page) -> Section:
        pages = []
        for file in sorted(files, key=lambda f: f.src_uri):
            if file.src_uri.startswith("notebooks/") and file.src_uri.endswith(".ipynb"):
                pages.append(_page(file, None, config))
        return Section(index.title or "Notebooks", [index] + pages)

    for uri, make in (("api/index.md", api_section), ("notebooks/index.md", notebook_section)):
        if not _replace(nav.items, uri, make):
            log.warning("the nav has no entry %s: its generated pages are left out", uri)
    pages = _get_by_type(nav.items, Page)
    _add_previous_and_next_links(pages)
    _add_parent_links(nav.items)
    return Navigation(nav.items, pages)


# ---------------------------------------------------------------------------
# generated Markdown
# ---------------------------------------------------------------------------

@lru_cache(maxsize=1)
def _griffe_package():
    """The package as griffe reads it, its docstrings already converted by the site's extension."""
    import griffe

    sys.path.insert(0, str(Path(__file__).resolve().parent))
    try:
        from griffe_rst import RstToMarkdown
    finally:
        sys.path.pop(0)
    ext = RstToMarkdown(warn_unresolved=False)  # mkdocstrings' own load reports broken references once
    return griffe.load(PACKAGE, search_paths=[str(ROOT)], docstring_parser="numpy",
                       extensions=griffe.load_extensions(ext))


def _one_line(text: str) -> str:
    return " ".join(text.split()).replace("|", r"\|")


def gen_commands(page) -> str:
    from optformation import cli

    out = []
    old = os.environ.get("COLUMNS")
    os.environ["COLUMNS"] = "88"  # fits the code block of the page
    try:
        for name, (_module, help_text) in cli.COMMANDS.items():
            parser = cli.build_parser(name)
            sub = next(a for a in parser._actions if a.__class__.__name__ == "_SubParsersAction")
            text = sub.choices[name].format_help()
            out.append(f"## `optformation {name}`\n\n{help_text[0].upper() + help_text[1:]}.\n\n"
                       f"```text\n{text.rstrip()}\n```\n")
        top = cli.build_parser().format_help()
    finally:
        if old is None:
            os.environ.pop("COLUMNS", None)
        else:
            os.environ["COLUMNS"] = old
    return f"```text\n{top.rstrip()}\n```\n\n" + "\n".join(out)


def _param_docs(cls_path: str) -> dict[str, str]:
    import griffe

    obj = _griffe_package()[cls_path.removeprefix(PACKAGE + ".")]
    out: dict[str, str] = {}
    if obj.docstring is None:
        return out
    for section in obj.docstring.parsed:
        if section.kind in (griffe.DocstringSectionKind.parameters, griffe.DocstringSectionKind.attributes):
            for item in section.value:
                text = item.description.split("\n\n")[0]
                out.setdefault(item.name, _one_line(text))
    return out


def _fmt(value) -> str:
    if isinstance(value, bool):
        return "`true`" if value else "`false`"
    if isinstance(value, str):
        return f'`"{value}"`'
    if isinstance(value, dict):
        return "table" if value else "`{}`"
    if isinstance(value, (list, tuple)):
        return "`[" + ", ".join(_fmt(v).strip("`") for v in value) + "]`"
    return f"`{value:g}`" if isinstance(value, float) else f"`{value}`"


def gen_params(page) -> str:
    from optformation import params as P

    kinds: dict[str, list[str]] = {}
    for kind, names in P.KIND_METHODS.items():
        for n in names:
            kinds.setdefault(n, []).append(kind)
    blocks = []
    extra = [("[mapping]", P.MappingParams), ("[stop]", P.StopParams)]
    entries = [(f'`name = "{n}"`', cls, kinds.get(n, [])) for n, cls in P.METHODS.items()]
    entries += [(f"`{t}`", cls, []) for t, cls in extra]
    for label, cls, ks in entries:
        path = f"{cls.__module__}.{cls.__qualname__}"
        docs = _param_docs(path)
        try:
            defaults = P.to_file_table(cls())
        except Exception:  # a class without defaults for every field
            defaults = {}
        keys = P.file_keys(cls)
        rows = []
        for f in dataclasses.fields(cls):
            key = keys[f.name]
            default = _fmt(defaults[key]) if key in defaults else "none"
            unit = " (degrees in files)" if f.metadata.get("unit") == "deg" else ""
            rows.append(f"| `{key}` | {default} | {docs.get(f.name, '')}{unit} |")
        where = f" (kind {', '.join(f'`{k}`' for k in ks)})" if ks else ""
        blocks.append(f"### {label}{where}\n\n[`{cls.__name__}`][{path}]: "
                      f"{_one_line((cls.__doc__ or '').strip().splitlines()[0]) if cls.__doc__ else ''}\n\n"
                      "| key | default | meaning |\n| --- | --- | --- |\n" + "\n".join(rows) + "\n")
    return "\n".join(blocks)


_NOTE = re.compile(r"Thesis note:\s*(.*)", re.S)


def gen_thesis_notes(page) -> str:
    pkg = _griffe_package()
    by_module: dict[str, list[tuple[str, str]]] = {}

    def walk(obj, seen):
        if id(obj) in seen:
            return
        seen.add(id(obj))
        if obj.docstring is not None:
            for para in re.split(r"\n\s*\n", obj.docstring.value):
                m = _NOTE.search(para)
                if m:
                    text = _one_line(textwrap.dedent(m.group(1)))
                    mod = obj.path if obj.is_module else obj.module.path
                    by_module.setdefault(mod, []).append((obj.path, text))
        for member in obj.members.values():
            if not member.is_alias:
                walk(member, seen)

    walk(pkg, set())
    public = {m for m, _ in public_modules()}
    out = []
    for mod in sorted(by_module):
        out.append(f"### `{mod}`\n")
        for path, text in by_module[mod]:
            private = any(p.startswith("_") for p in path.split("."))
            name = f"`{path}`" if private or mod not in public else f"[`{path}`][{path}]"
            out.append(f"- {name}: {text}")
        out.append("")
    return "\n".join(out)


def gen_api_modules(page) -> str:
    rows = []
    order = {t: k for k, (t, _) in enumerate(API_GROUPS)}
    for module, line in sorted(public_modules(), key=lambda m: (order.get(_group_of(m[0]), len(order)), m[0])):
        rows.append(f"| [`{module}`]({module}.md) | {_group_of(module)} | {_one_line(_md_line(module, line))} |")
    return "| module | layer | what it holds |\n| --- | --- | --- |\n" + "\n".join(rows) + "\n"


def _md_line(module: str, line: str) -> str:
    """A docstring's first line with its Sphinx roles converted."""
    pkg = _griffe_package()
    obj = pkg if module == PACKAGE else pkg[module.removeprefix(PACKAGE + ".")]
    value = obj.docstring.value if obj.docstring is not None else line
    return value.strip().split("\n\n")[0]


def gen_facade(page) -> str:
    import optformation

    pkg = _griffe_package()
    rows = []
    for name in optformation.__all__:
        if name.startswith("__"):
            continue
        member = pkg.members.get(name)
        try:
            target = member.final_target if member is not None and member.is_alias else member
        except Exception:
            target = None
        if target is None:
            rows.append(f"| `{name}` | | |")
            continue
        doc = target.docstring.value.strip().split("\n\n")[0] if target.docstring is not None else ""
        rows.append(f"| [`{name}`][{target.path}] | `{target.path}` | {_one_line(doc)} |")
    return ("Everything below is importable as `optformation.NAME` (`import optformation as of`).\n\n"
            "| name | defined in | what it is |\n| --- | --- | --- |\n" + "\n".join(rows) + "\n")


GENERATORS = {
    "commands": gen_commands,
    "params": gen_params,
    "thesis-notes": gen_thesis_notes,
    "api-modules": gen_api_modules,
    "facade": gen_facade,
}


def on_page_markdown(markdown: str, page, config, files) -> str:
    def expand(m: re.Match) -> str:
        name = m.group(1)
        if name not in GENERATORS:
            log.warning("%s: unknown marker <!-- optformation:%s --> (known: %s)", page.file.src_uri, name,
                        ", ".join(GENERATORS))
            return m.group(0)
        with contextlib.redirect_stdout(io.StringIO()):
            return GENERATORS[name](page)

    return _MARKER.sub(expand, markdown)
