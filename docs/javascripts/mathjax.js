// MathJax 3 for the site.  API pages: pymdownx.arithmatex (generic mode) turns the docstrings'
// :math: roles and .. math:: blocks into \( \) and \[ \] inside elements of class "arithmatex".
// Notebook pages (mkdocs-jupyter): the markdown cells keep their $ $ and $$ $$ inside
// "jp-RenderedMarkdown".  Inside the page body (class "md-typeset") only those two are typeset
// (MathJax ignores a class and everything below it, unless an element below has a process class),
// so a "$" elsewhere in a page stays text.
window.MathJax = {
  tex: {
    inlineMath: [["\\(", "\\)"], ["$", "$"]],
    displayMath: [["\\[", "\\]"], ["$$", "$$"]],
    processEscapes: true,
    processEnvironments: true
  },
  options: {
    ignoreHtmlClass: "md-typeset",
    processHtmlClass: "arithmatex|jp-RenderedMarkdown"
  }
};

if (typeof document$ !== "undefined") {
  // mkdocs-material's instant navigation: typeset each page as it is shown
  document$.subscribe(() => {
    if (window.MathJax && MathJax.typesetPromise) {
      MathJax.startup.output.clearCache();
      MathJax.typesetClear();
      MathJax.texReset();
      MathJax.typesetPromise();
    }
  });
}
