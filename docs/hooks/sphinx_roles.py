"""MkDocs hook: the docstrings' Sphinx roles (``:func:`name```) become links in the API reference.

The project's docstrings cross-reference with Sphinx roles, which Markdown renders as the role's
name before a code span (":func:<code>name</code>"). This hook turns each into an optional
mkdocs-autorefs reference: a link where ``name`` is a documented object's full path, the plain
code span otherwise (a name relative to its module, or an object outside the reference).
"""

from __future__ import annotations

import re

ROLE = re.compile(r":(?:py:)?(?:func|meth|attr|class|mod|data|obj|exc|const):<code>([^<]+)</code>")


def on_page_content(html: str, **kwargs) -> str:
    return ROLE.sub(lambda match: f'<autoref identifier="{match[1].lstrip("~.")}" optional><code>{match[1]}</code></autoref>', html)
