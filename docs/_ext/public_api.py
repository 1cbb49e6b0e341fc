"""Sphinx extension: the API reference covers exactly ``adaptive_tracking.__all__``.

At ``builder-inited`` it reads the autosummary entries of ``api/*.rst`` (lines such as
``   adaptive_tracking.ABTTC`` inside an ``.. autosummary::`` block) and warns, which fails a
``-W`` build, for every public name that has no entry and for every entry that is not public.
A name added to ``__all__`` therefore cannot be left out of the reference silently.

A public module (``adaptive_tracking.controller_registry``) is documented under that alias with
``:imported-members:`` (autodoc would otherwise drop every member, whose ``__module__`` is the
real module's name); ``_skip_foreign_members`` then keeps only what the real module defines,
not what it imports.
"""

from __future__ import annotations

import re
from pathlib import Path

from sphinx.util import logging

logger = logging.getLogger(__name__)

PACKAGE = "adaptive_tracking"
_DIRECTIVE = re.compile(r"^\.\. autosummary::")
_ENTRY = re.compile(rf"^\s+~?{PACKAGE}\.(\w+)\s*$")


def documented_names(api_dir: Path) -> dict[str, Path]:
    """Public name -> the api/*.rst file whose autosummary block lists it."""
    found: dict[str, Path] = {}
    for source in sorted(api_dir.glob("*.rst")):
        inside = False
        for line in source.read_text(encoding="utf-8").splitlines():
            if _DIRECTIVE.match(line):
                inside = True
            elif inside and line and not line[0].isspace():
                inside = False
            elif inside and (match := _ENTRY.match(line)):
                found.setdefault(match.group(1), source)
    return found


def _check_coverage(app) -> None:
    import adaptive_tracking

    listed = documented_names(Path(app.srcdir) / "api")
    public = set(adaptive_tracking.__all__)
    for name in sorted(public - set(listed)):
        logger.warning("API reference: public name adaptive_tracking.%s has no autosummary "
                       "entry in docs/api/*.rst", name)
    for name in sorted(set(listed) - public):
        logger.warning("API reference: %s lists adaptive_tracking.%s, which is not in "
                       "adaptive_tracking.__all__", listed[name].name, name)


def _public_module_names() -> set[str]:
    """Real ``__name__`` of every module that ``adaptive_tracking.__all__`` exports."""
    import inspect

    import adaptive_tracking

    return {value.__name__ for value in (getattr(adaptive_tracking, name)
                                         for name in adaptive_tracking.__all__)
            if inspect.ismodule(value)}


def _skip_foreign_members(app, what, name, obj, skip, options):
    if what == "module" and getattr(obj, "__module__", None) not in _public_module_names():
        return True  # imported into the module, documented (if public) on its own page
    return None


def setup(app):
    app.connect("builder-inited", _check_coverage)
    app.connect("autodoc-skip-member", _skip_foreign_members)
    return {"parallel_read_safe": True, "parallel_write_safe": True}
