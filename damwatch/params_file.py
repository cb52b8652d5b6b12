"""``params.yaml`` written from the typed sections: every default, and what each means.

The sections of :mod:`damwatch.params` hold the defaults (their fields) and the meaning of
every field (the ``Attributes`` of each section's docstring). :func:`render_params` writes
them out as ``params.yaml``, one key per field in the models' order, each with the first
sentence of its documentation as a comment, so that the file DVC reads and a user edits
says what the code says and nothing else (``damwatch params --write-defaults``; a test
fails when the committed file is not what this renders).
"""

from __future__ import annotations

import inspect
import re
import textwrap
from typing import Any

import yaml
from pydantic import BaseModel

from damwatch.params import Params

__all__ = ["field_docs", "render_params", "section_summary"]

COMMENT_COLUMN = 28
"""Where an inline comment starts (``key: value`` shorter than this is padded to it)."""
WIDTH = 100
"""Longest line written; a comment that does not fit beside its key goes above it."""

_ATTRIBUTES = re.compile(r"^Attributes\n-+\n(.*?)(?=\n\S[^\n]*\n-+\n|\Z)", re.S | re.M)


def field_docs(section: type[BaseModel]) -> dict[str, tuple[str, ...]]:
    """The ``Attributes`` entries of a section's docstring: entry text → the fields it names.

    An entry names one field or several (``lr0, lrf``) on its first line; its text is the
    indented lines below, joined. Entries are returned in the docstring's order.
    """
    doc = inspect.cleandoc(section.__doc__ or "")
    found = _ATTRIBUTES.search(doc)
    entries: dict[str, tuple[str, ...]] = {}
    if found is None:
        return entries
    names: tuple[str, ...] = ()
    text: list[str] = []

    def close() -> None:
        if names:
            entries[" ".join(text)] = names

    for line in found.group(1).split("\n"):
        if line and not line.startswith(" "):
            close()
            names, text = tuple(n.strip() for n in line.split(",")), []
        elif line.strip():
            text.append(line.strip())
    close()
    return entries


def section_summary(section: type[BaseModel]) -> str:
    """The first sentence of a section's docstring without its ``name:`` lead (``the digital twin``)."""
    lead = " ".join(inspect.cleandoc(section.__doc__ or "").split("\n\n", 1)[0].split())
    lead = re.sub(r"^``[\w.]+:?``\s*[—-]\s*", "", lead)
    return _plain(_first_sentence(lead)).rstrip(".")


def _first_sentence(text: str) -> str:
    """Up to the first full stop outside brackets and code (``e.g.`` and ``1.5`` do not end it)."""
    depth, code = 0, False
    for i, ch in enumerate(text):
        if text.startswith("``", i):
            code = not code
        elif ch in "([":
            depth += 1
        elif ch in ")]":
            depth = max(depth - 1, 0)
        elif (
            ch == "."
            and not depth
            and not code
            and (i + 1 == len(text) or text[i + 1] == " ")
            and not text[max(0, i - 3) : i + 1].endswith(("e.g.", "i.e.", "cf."))
        ):
            return text[: i + 1]
    return text


_YAML_WORDS = {"``None``": "null", "``True``": "true", "``False``": "false"}


def _plain(text: str) -> str:
    """Docstring markup as plain text: ``code`` and :role:`target` without their markup,
    Python's ``None``/``True``/``False`` as YAML writes them."""
    for python, word in _YAML_WORDS.items():
        text = text.replace(python, word)
    text = re.sub(r":\w+:`~?([^`]+)`", r"\1", text)
    return text.replace("``", "")


def _scalar(value: Any) -> str:
    dumped = yaml.safe_dump(value, default_flow_style=True, allow_unicode=True, width=10_000)
    return dumped.removesuffix("\n...\n").strip()


def _lines(model: BaseModel, indent: str) -> list[str]:
    cls = type(model)
    docs = {names[0]: _plain(_first_sentence(text)) for text, names in field_docs(cls).items()}
    out: list[str] = []
    for name in cls.model_fields:
        value = getattr(model, name)
        if isinstance(value, BaseModel):
            out += _keyed(f"{indent}{name}:", section_summary(type(value)))
            out += _lines(value, indent + "  ")
            continue
        out += _keyed(f"{indent}{name}: {_scalar(value)}", docs.get(name, ""))
    return out


def _keyed(line: str, comment: str) -> list[str]:
    """``line`` with ``comment`` beside it, or above it (wrapped) where it does not fit."""
    if not comment:
        return [line]
    beside = f"{line:<{COMMENT_COLUMN - 2}}  # {comment}"
    if len(beside) <= WIDTH:
        return [beside]
    indent = line[: len(line) - len(line.lstrip())]
    wrapped = textwrap.wrap(comment, WIDTH - len(indent) - 2)
    return [f"{indent}# {w}" for w in wrapped] + [line]


def render_params(params: Params | None = None) -> str:
    """``params.yaml``'s text for ``params`` (the defaults when ``None``)."""
    p = params or Params()
    out = [
        "# Every knob of damwatch, one section per stage. Unknown keys are errors.",
        "# Written by `damwatch params --write-defaults` from damwatch/params.py (the defaults and",
        "# the meaning of each field); edit a value here, its meaning there.",
    ]
    for name in type(p).model_fields:
        section = getattr(p, name)
        out += ["", *_keyed(f"{name}:", section_summary(type(section))), *_lines(section, "  ")]
    return "\n".join(out) + "\n"
