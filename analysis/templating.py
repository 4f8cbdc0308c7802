"""The HTML reports' Jinja2 environment: templates in analysis/templates/ (package data),
autoescape on for every template, so user text (profile, matrix and aircraft names, notes,
failure reasons) can never become markup; an undefined name is an error, not blank."""
from __future__ import annotations

from functools import lru_cache


@lru_cache(maxsize=1)
def environment():
    import jinja2

    return jinja2.Environment(loader=jinja2.PackageLoader("analysis", "templates"),
                              autoescape=True, undefined=jinja2.StrictUndefined,
                              trim_blocks=True, lstrip_blocks=True, keep_trailing_newline=True)


def render(template: str, **context) -> str:
    return environment().get_template(template).render(**context)
