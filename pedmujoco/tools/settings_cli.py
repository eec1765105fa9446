"""One settings dataclass -> command-line options, with each field's docstring as its help.

Why one helper: every command (training, BC, extraction) keeps its settings in one frozen
dataclass with a docstring under each field (CleanRL's single-settings style), and the
``--help`` text must be that docstring, not a second copy that drifts.
"""

from __future__ import annotations

import argparse
import ast
import dataclasses
import inspect
import textwrap
from collections.abc import Iterable
from typing import Any


def field_docs(cls: type) -> dict[str, str]:
    """The attribute docstrings of a dataclass (the string right under each field), ready to be
    argparse help: a literal ``%`` is doubled, because argparse formats help with ``%``
    (a docstring saying "10% margins" made ``--help`` crash)."""
    tree = ast.parse(textwrap.dedent(inspect.getsource(cls)))
    body = tree.body[0].body  # type: ignore[attr-defined]
    docs: dict[str, str] = {}
    for a, b in zip(body, body[1:], strict=False):
        if (isinstance(a, ast.AnnAssign) and isinstance(a.target, ast.Name)
                and isinstance(b, ast.Expr) and isinstance(b.value, ast.Constant)):
            docs[a.target.id] = " ".join(str(b.value.value).split()).replace("%", "%%")
    return docs


def option_name(field: str) -> str:
    return "--" + field.replace("_", "-")


def add_fields(parser: argparse.ArgumentParser, cls: type, *, given_only: bool = False,
               skip: Iterable[str] = (), required: Iterable[str] = ()) -> None:
    """An option per field of ``cls`` (type from the default; tuples take several values).

    ``given_only``: the option's default is None, so the caller can tell which settings
    were given on the command line; otherwise it is the field's default.
    """
    docs, skip, required = field_docs(cls), set(skip), set(required)
    for f in dataclasses.fields(cls):
        if f.name in skip:
            continue
        default: Any = f.default
        kw: dict[str, Any] = {"help": f"{docs.get(f.name, '')} (default: {default!r})",
                              "default": None if given_only else default}
        if isinstance(default, tuple):
            kw.update(type=type(default[0]) if default else str, nargs="+")
        else:
            kw["type"] = type(default)
        if f.name in required:
            kw["required"] = True
        parser.add_argument(option_name(f.name), **kw)
