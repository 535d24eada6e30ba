"""The docs site (``mkdocs.yml``, ``docs/``): it builds with ``--strict``, and strict means something.

- the whole site builds with ``python -m mkdocs build --strict`` into a
  temporary directory (one build for the module), and the pages that must be
  there are: the API page of ``optformation.separation.min_distance`` carries
  its signature (every parameter that ``inspect.signature`` gives), every
  public module of the package has an API page, every notebook of
  ``notebooks/`` has a page showing its first heading, the commands page
  holds the ``--help`` of every command of ``optformation.cli.COMMANDS``, the
  problem-files page lists every file key of every method's parameter
  dataclass, the gallery images are copied, and no page shows raw Sphinx
  markup (``:func:`` roles, ``.. math::``);
- strict mode fails on a cross-reference to no object, on a docstring role
  naming no object and on a nav entry for a missing page (a small site in a
  temporary directory, with the same extension);
- the griffe extension that turns the docstrings' reStructuredText into
  Markdown, unit by unit: roles resolved as Sphinx resolves them (scope,
  ``~``, relative ``.mod``, moved names), external and private names as
  plain code, ``:math:`` and ``.. math::`` for MathJax, RST tables;
- the code of the getting-started page runs.

The docs packages are in the ``test`` extra (through ``optformation[docs]``):
if they are missing, these tests fail with the install command rather than
skip.
"""

from __future__ import annotations

import dataclasses
import html
import importlib
import inspect
import os
import re
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
EXT_DIR = ROOT / "docs" / "_ext"
DOCS_PACKAGES = ("mkdocs", "material", "mkdocstrings", "mkdocstrings_handlers.python", "mkdocs_jupyter", "griffe")


def _require_docs_packages() -> None:
    missing = []
    for name in DOCS_PACKAGES:
        try:
            importlib.import_module(name)
        except ImportError:
            missing.append(name)
    if missing:
        pytest.fail(f"the docs packages are not installed ({', '.join(missing)} missing): "
                    f'python -m pip install -e ".[docs]"  (the "test" extra includes them)', pytrace=False)


def _mkdocs(config: Path, site: Path, cwd: Path) -> subprocess.CompletedProcess:
    env = dict(os.environ, NO_MKDOCS_2_WARNING="1", PYTHONDONTWRITEBYTECODE="1")
    return subprocess.run(
        [sys.executable, "-m", "mkdocs", "build", "--strict", "--config-file", str(config), "--site-dir", str(site)],
        cwd=cwd, env=env, capture_output=True, text=True, timeout=600,
    )


@pytest.fixture(scope="module")
def site(tmp_path_factory) -> Path:
    _require_docs_packages()
    out = tmp_path_factory.mktemp("site")
    proc = _mkdocs(ROOT / "mkdocs.yml", out, ROOT)
    assert proc.returncode == 0, f"mkdocs build --strict failed:\n{proc.stdout[-4000:]}\n{proc.stderr[-8000:]}"
    return out


def _text(path: Path) -> str:
    """The visible text of an HTML page (tags dropped, entities decoded, whitespace collapsed)."""
    raw = path.read_text(encoding="utf-8")
    raw = re.sub(r"<(script|style)\b.*?</\1>", " ", raw, flags=re.S)
    return " ".join(html.unescape(re.sub(r"<[^>]+>", " ", raw)).split())


def _page(site: Path, uri: str) -> Path:
    path = site / uri / "index.html"
    assert path.is_file(), f"no page {uri}/ in the site"
    return path


# ---------------------------------------------------------------------------
# the real site
# ---------------------------------------------------------------------------

def test_min_distance_page_has_its_signature(site):
    from optformation.separation import min_distance

    raw = _page(site, "api/optformation.separation").read_text(encoding="utf-8")
    start = raw.find('id="optformation.separation.min_distance"')
    assert start >= 0, "no anchor for optformation.separation.min_distance"
    m = re.search(r'<div class="doc-signature[^"]*">(.*?)</div>', raw[start:], re.S)
    assert m, "no signature block after the min_distance heading"
    signature = " ".join(html.unescape(re.sub(r"<[^>]+>", "", m.group(1))).split())
    assert signature.startswith("min_distance(")
    for name in inspect.signature(min_distance).parameters:
        assert re.search(rf"\b{name}\b", signature), (name, signature)
    # the docstring's first line is there too
    first = inspect.getdoc(min_distance).splitlines()[0]
    assert first in _text(_page(site, "api/optformation.separation"))


def test_every_public_module_has_an_api_page(site):
    modules = []
    for path in (ROOT / "optformation").rglob("*.py"):
        parts = list(path.relative_to(ROOT).with_suffix("").parts)
        if parts[-1] == "__init__":
            parts = parts[:-1]
        if any(p.startswith("_") for p in parts):
            continue
        rel = path.relative_to(ROOT).parts
        if any(not (ROOT.joinpath(*rel[:k]) / "__init__.py").is_file() for k in range(1, len(rel))):
            continue  # package data, not a module
        source = path.read_text(encoding="utf-8")
        doc = re.match(r'\s*[rR]?("""|\'\'\')(.*?)\1', source, re.S)
        if doc and doc.group(2).lstrip().startswith("Deprecated"):
            continue
        modules.append(".".join(parts))
    assert "optformation.separation" in modules and "optformation.thesis.search" in modules
    for module in modules:
        page = _page(site, f"api/{module}")
        assert f'id="{module}"' in page.read_text(encoding="utf-8"), module


def test_every_notebook_has_a_page(site):
    import nbformat

    notebooks = sorted((ROOT / "notebooks").glob("*.ipynb"))
    assert notebooks
    for nb_path in notebooks:
        nb = nbformat.read(nb_path, as_version=4)
        heading = next(c.source for c in nb.cells if c.cell_type == "markdown").splitlines()[0].lstrip("# ").strip()
        text = _text(_page(site, f"notebooks/{nb_path.stem}"))
        assert heading in text, (nb_path.name, heading)
        code = next(c.source for c in nb.cells if c.cell_type == "code").strip().splitlines()[0]
        assert " ".join(code.split()) in text, (nb_path.name, code)


def test_commands_page_has_every_help(site):
    from optformation import cli

    text = _text(_page(site, "commands"))
    for name in cli.COMMANDS:
        assert f"optformation {name}" in text
        sub = cli.build_parser(name)._subparsers._group_actions[0].choices[name]
        for action in sub._actions:
            for flag in action.option_strings:
                assert flag in text, (name, flag)


def test_problem_files_page_lists_every_method_key(site):
    from optformation import params

    text = _text(_page(site, "problem-files"))
    for method, cls in params.METHODS.items():
        assert f'name = "{method}"' in text
        for f in dataclasses.fields(cls):
            key = f.metadata.get("file_key") or f.name
            assert key in text, (method, key)


def test_gallery_images_are_copied(site):
    images = sorted((ROOT / "docs" / "gallery").glob("*.png"))
    assert images
    page = _page(site, "figures").read_text(encoding="utf-8")
    for image in images:
        assert (site / "gallery" / image.name).read_bytes() == image.read_bytes()
        assert f"gallery/{image.name}" in page, image.name


def test_no_raw_sphinx_markup_in_pages(site):
    bad = re.compile(r":(func|class|meth|mod|attr|data|exc|obj|math):`|\.\. (math|code-block)::")
    pages = list(site.rglob("*.html"))
    assert len(pages) > 50
    for page in pages:
        m = bad.search(page.read_text(encoding="utf-8"))
        assert m is None, (str(page.relative_to(site)), m.group(0) if m else "")


def test_cross_references_are_links(site):
    raw = _page(site, "api/optformation.simulation").read_text(encoding="utf-8")
    # :func:`formation_error` in the module docstring -> a link to its anchor on the same page
    assert re.search(r'<a class="autorefs autorefs-internal"[^>]*href="#optformation.simulation.formation_error"', raw)
    # :math: -> MathJax input
    assert '<span class="arithmatex">\\(' in raw
    assert '<div class="arithmatex">' in raw


# ---------------------------------------------------------------------------
# strict means strict: a small site with one broken thing at a time
# ---------------------------------------------------------------------------

SMALL_CONFIG = """\
site_name: t
docs_dir: docs
strict: true
validation:
  nav: {{omitted_files: warn, not_found: warn}}
  links: {{not_found: warn, anchors: warn}}
nav: {nav}
plugins:
  - autorefs
  - mkdocstrings:
      handlers:
        python:
          paths: [src]
          options:
            docstring_style: numpy
            extensions:
              - {ext}:RstToMarkdown
            filters: ["!^_"]
            show_if_no_docstring: true
"""


def _small_site(tmp_path: Path, *, docstring: str, page: str, nav: str) -> subprocess.CompletedProcess:
    pkg = tmp_path / "src" / "optformation"
    pkg.mkdir(parents=True)
    (pkg / "__init__.py").write_text(f'"""A package."""\n\n\ndef real():\n    """{docstring}"""\n')
    (tmp_path / "docs").mkdir()
    (tmp_path / "docs" / "index.md").write_text(page + "\n\n::: optformation\n")
    (tmp_path / "mkdocs.yml").write_text(SMALL_CONFIG.format(nav=nav, ext=EXT_DIR / "griffe_rst.py"))
    return _mkdocs(tmp_path / "mkdocs.yml", tmp_path / "site", tmp_path)


@pytest.mark.parametrize("broken", ["nothing", "xref", "role", "nav"])
def test_strict_build_fails_on_a_broken_reference(tmp_path, broken):
    _require_docs_packages()
    ok_nav = "[{Home: index.md}]"
    cases = {
        "nothing": dict(docstring="See :func:`real`.", page="# Home", nav=ok_nav),
        "xref": dict(docstring="See :func:`real`.", page="# Home\n\nSee [`x`][optformation.nowhere].", nav=ok_nav),
        "role": dict(docstring="See :func:`nowhere`.", page="# Home", nav=ok_nav),
        "nav": dict(docstring="See :func:`real`.", page="# Home", nav="[{Home: index.md}, {Gone: gone.md}]"),
    }
    proc = _small_site(tmp_path, **cases[broken])
    out = proc.stdout + proc.stderr
    if broken == "nothing":
        assert proc.returncode == 0, out
        assert 'href="#optformation.real"' in (tmp_path / "site" / "index.html").read_text()
        return
    assert proc.returncode != 0, out
    expected = {"xref": "optformation.nowhere", "role": ":func:`nowhere` does not resolve", "nav": "gone.md"}[broken]
    assert expected in out, out


# ---------------------------------------------------------------------------
# the extension, unit by unit
# ---------------------------------------------------------------------------

@pytest.fixture(scope="module")
def ext():
    _require_docs_packages()
    import griffe

    sys.path.insert(0, str(EXT_DIR))
    try:
        import griffe_rst
    finally:
        sys.path.remove(str(EXT_DIR))
    e = griffe_rst.RstToMarkdown(warn_unresolved=True)
    pkg = griffe.load("optformation", search_paths=[str(ROOT)], docstring_parser="numpy")
    e._pkg = pkg  # resolution only: the docstrings are converted one by one below
    return e, pkg, griffe_rst


def test_roles_resolve_like_sphinx(ext, caplog):
    e, pkg, _ = ext
    sep = pkg["separation"]
    assignment = pkg["assignment"]
    thesis = pkg["thesis"]
    # a name of the module itself; a func gets parentheses
    assert e.convert(":func:`min_distance`", sep) == "[`min_distance()`][optformation.separation.min_distance]"
    # a name imported into the scope is followed to its definition
    assert e.convert(":class:`Ellipse`", sep) == "[`Ellipse`][optformation.geometry.Ellipse]"
    # ~ shows the last component; an explicit title is kept
    assert e.convert(":class:`~optformation.geometry.EllipseArray`", assignment) == \
        "[`EllipseArray`][optformation.geometry.EllipseArray]"
    assert e.convert(":func:`the exact one <optformation.assignment.assign>`", sep) == \
        "[`the exact one`][optformation.assignment.assign]"
    # a relative module of a package
    assert e.convert(":mod:`.search`", thesis) == "[`search`][optformation.thesis.search]"
    # a method named from its class's own docstring
    ellipse = pkg["geometry.Ellipse"]
    assert e.convert(":meth:`support_point`", ellipse) == \
        "[`support_point()`][optformation.geometry.Ellipse.support_point]"
    # external and builtin names are code, not links
    assert e.convert(":class:`scipy.spatial.cKDTree`", sep) == "`scipy.spatial.cKDTree`"
    assert e.convert(":class:`ValueError`", sep) == "`ValueError`"
    # a private object exists but is not rendered: code
    assert e.convert(":func:`optformation._validate.as_rng`", sep) == "`optformation._validate.as_rng()`"
    assert not [r for r in caplog.records if r.levelname == "WARNING"]
    # a name of nothing is a warning (strict builds fail on it)
    with caplog.at_level("WARNING"):
        assert e.convert(":func:`no_such_function`", sep) == "`no_such_function()`"
    assert any("no_such_function" in r.getMessage() for r in caplog.records)


def test_moved_names_resolve_to_their_new_home(ext):
    """A moved name (``__getattr__ = moved(...)``) links to the object the module hands out at run time."""
    e, pkg, _ = ext
    import optformation.simulation as simulation_module

    with pytest.warns(DeprecationWarning):
        runtime = simulation_module.run_problem
    out = e.convert(":func:`run_problem`", pkg["simulation"])
    m = re.fullmatch(r"\[`run_problem\(\)`\]\[([\w.]+)\]", out)
    assert m, out
    module, _, attr = m.group(1).rpartition(".")
    assert getattr(importlib.import_module(module), attr) is runtime


def test_math_and_blocks(ext):
    e, pkg, m = ext
    scope = pkg["geometry"]
    assert e.convert(r"width :math:`\sqrt{a^2+b^2}` here", scope) == r"width \(\sqrt{a^2+b^2}\) here"
    doc = textwrap.dedent(r"""
        Intro

        .. math::

            a = b

            c = d

        after
        """).strip()
    out = e.convert(doc, scope)
    assert out.split("\n") == ["Intro", "", "", "$$", "a = b", "$$", "", "", "$$", "c = d", "$$", "", "", "after"]
    out = e.convert("Run it::\n\n    python x.py\n\nDone.", scope)
    assert out.split("\n") == ["Run it:", "", "```", "python x.py", "```", "", "Done."]
    out = e.convert(">>> 1 + 1\n2\n\nText.", scope)
    assert out.split("\n") == ["", "```pycon", ">>> 1 + 1", "2", "```", "", "Text."]


def test_rst_simple_table(ext):
    e, pkg, _ = ext
    table = textwrap.dedent("""
        ====  ===============  =====
        name  class            kind
        ====  ===============  =====
        a     :class:`Ellipse` one two
        b     x                three
        ====  ===============  =====
        """).strip()
    out = e.convert(table, pkg["separation"]).strip().split("\n")
    assert out[0] == "| name | class | kind |"
    assert out[1] == "| --- | --- | --- |"
    assert out[2] == "| a | [`Ellipse`][optformation.geometry.Ellipse] | one two |"
    assert out[3] == "| b | x | three |"
    assert len(out) == 4


def test_every_role_of_the_package_resolves(ext, caplog):
    """No docstring of the package names an object that does not exist (what the strict build reports)."""
    e, pkg, _ = ext
    seen: set[int] = set()
    count = 0

    def walk(obj):
        nonlocal count
        if id(obj) in seen:
            return
        seen.add(id(obj))
        if obj.docstring is not None:
            e.convert(obj.docstring.value, obj)
            count += 1
        for member in obj.members.values():
            if not member.is_alias:
                walk(member)

    with caplog.at_level("WARNING"):
        walk(pkg)
    assert count > 100
    broken = [r.getMessage() for r in caplog.records if "does not resolve" in r.getMessage()]
    assert not broken, "\n".join(broken)


# ---------------------------------------------------------------------------
# the getting-started page's code runs
# ---------------------------------------------------------------------------

def test_getting_started_code_runs(tmp_path):
    text = (ROOT / "docs" / "getting-started.md").read_text(encoding="utf-8")
    blocks = re.findall(r"```python\n(.*?)```", text, re.S)
    assert blocks
    code = "\n".join(blocks)
    proc = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True, timeout=300,
                          env=dict(os.environ, MPLBACKEND="Agg"))
    assert proc.returncode == 0, proc.stderr[-4000:]
    assert proc.stdout.strip()
