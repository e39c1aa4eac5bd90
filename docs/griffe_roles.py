"""Griffe extension of the docs site (mkdocs.yml): the Sphinx roles of ccsbench's docstrings
(``:func:`load_episodes```, ``:class:`~pkg.Name```) become code spans, so the API reference shows
``load_episodes`` instead of the role's markup."""

from __future__ import annotations

import re
from typing import Any

import griffe

#: A Sphinx cross-reference role; the leading ``~`` (show the last part only) is honoured.
ROLE = re.compile(r":(?:func|class|meth|mod|data|attr|exc|obj|const):`(~?)([^`]+)`")


def plain(text: str) -> str:
    """``text`` with every Sphinx role replaced by a code span of its target."""
    return ROLE.sub(lambda m: f"``{m.group(2).rsplit('.', 1)[-1] if m.group(1) else m.group(2)}``", text)


class SphinxRoles(griffe.Extension):
    """Rewrites each docstring as it is loaded."""

    def on_instance(self, *, obj: griffe.Object, **kwargs: Any) -> None:
        if obj.docstring is not None:
            obj.docstring.value = plain(obj.docstring.value)
