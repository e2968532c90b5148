"""Math rendered to MathML at build time (``latex2mathml``): no script, nothing fetched.

Sphinx's default renderer, MathJax, loads its script from a CDN, which an offline reader
(and the browser test of the site) cannot reach; browsers render MathML natively.
"""

from __future__ import annotations

from typing import Any

from docutils import nodes
from latex2mathml.converter import convert
from sphinx.application import Sphinx


def _inline(self: Any, node: nodes.Element) -> None:
    self.body.append(
        self.starttag(node, "span", "", CLASS="math") + convert(node.astext()) + "</span>"
    )
    raise nodes.SkipNode


def _block(self: Any, node: nodes.Element) -> None:
    # a blank line separates equations within one directive, as in LaTeX's and MathJax's reading
    parts = [p for p in node.astext().split("\n\n") if p.strip()]
    self.body.append(self.starttag(node, "div", CLASS="math"))
    self.body.extend(convert(p, display="block") for p in parts)
    self.body.append("</div>\n")
    raise nodes.SkipNode


def setup(app: Sphinx) -> dict[str, Any]:
    app.add_html_math_renderer("mathml", (_inline, None), (_block, None))
    return {"parallel_read_safe": True, "parallel_write_safe": True}
