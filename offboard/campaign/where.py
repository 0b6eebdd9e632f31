"""``--where``: a small filter language over a results table's columns, parsed here (never ``eval``). Pure.

    where   := clause ("and" clause)*
    clause  := "not" clause | COLUMN | COLUMN OP literal
    OP      := < | <= | > | >= | == | !=
    literal := number | 'text' | "text" | true | false

A bare column is true when its value is truthy (``completed``); a comparison with a missing (null) value is
false. Columns are named as in the table (``segment.circle.rms_position_error_m``, ``host.wall_time_s``).
"""

from __future__ import annotations

import math
import operator
import re
from collections.abc import Callable, Collection, Mapping
from typing import Any

from offboard.errors import OffboardError

Row = Mapping[str, Any]
Predicate = Callable[[Row], bool]

_OPS: dict[str, Callable[[Any, Any], bool]] = {
    "<": operator.lt,
    "<=": operator.le,
    ">": operator.gt,
    ">=": operator.ge,
    "==": operator.eq,
    "!=": operator.ne,
}
_TOKEN = re.compile(
    r"\s*(?:(?P<op><=|>=|==|!=|<|>)|(?P<str>'[^']*'|\"[^\"]*\")|(?P<num>[-+]?(?:\d+\.?\d*|\.\d+)(?:[eE][-+]?\d+)?)"
    r"|(?P<word>[A-Za-z_][\w.#-]*))"
)


class WhereError(OffboardError):
    """A --where expression that cannot be parsed or names an unknown column (exit 2)."""


def parse_where(text: str, columns: Collection[str]) -> Predicate:
    """The predicate ``text`` spells, over rows with ``columns``."""
    tokens = _tokens(text)
    clauses: list[Predicate] = []
    i = 0
    while True:
        clause, i = _clause(text, tokens, i, columns)
        clauses.append(clause)
        if i == len(tokens):
            break
        if tokens[i] != ("word", "and"):
            raise WhereError(f"--where {text!r}: expected 'and' before {tokens[i][1]!r}")
        i += 1
    return lambda row: all(c(row) for c in clauses)


def _tokens(text: str) -> list[tuple[str, str]]:
    tokens: list[tuple[str, str]] = []
    pos = 0
    while pos < len(text):
        if text[pos:].strip() == "":
            break
        m = _TOKEN.match(text, pos)
        if m is None:
            raise WhereError(f"--where {text!r}: cannot read {text[pos:].strip()!r}")
        kind = m.lastgroup
        assert kind is not None
        tokens.append((kind, m.group(kind)))
        pos = m.end()
    if not tokens:
        raise WhereError("--where: empty expression")
    return tokens


def _clause(text: str, tokens: list[tuple[str, str]], i: int, columns: Collection[str]) -> tuple[Predicate, int]:
    if i >= len(tokens):
        raise WhereError(f"--where {text!r}: ends where a column was expected")
    kind, word = tokens[i]
    if (kind, word) == ("word", "not"):
        inner, j = _clause(text, tokens, i + 1, columns)
        return (lambda row: not inner(row)), j
    if kind != "word" or word in ("and", "not"):
        raise WhereError(f"--where {text!r}: expected a column name, got {word!r}")
    if word not in columns:
        raise WhereError(f"--where {text!r}: no column {word!r} in the results")
    if i + 1 < len(tokens) and tokens[i + 1][0] == "op":
        if i + 2 >= len(tokens):
            raise WhereError(f"--where {text!r}: {tokens[i + 1][1]} needs a number or a string after it")
        op, literal = _OPS[tokens[i + 1][1]], _literal(text, tokens[i + 2])
        return (lambda row: _compare(op, row.get(word), literal)), i + 3
    return (lambda row: bool(row.get(word))), i + 1


def _literal(text: str, token: tuple[str, str]) -> Any:
    kind, value = token
    if kind == "num":
        return float(value)
    if kind == "str":
        return value[1:-1]
    if kind == "word" and value in ("true", "false"):
        return value == "true"
    raise WhereError(f"--where {text!r}: expected a number or a quoted string, got {value!r}")


def _compare(op: Callable[[Any, Any], bool], value: Any, literal: Any) -> bool:
    if value is None or (isinstance(value, float) and math.isnan(value)):
        return False
    try:
        return bool(op(value, literal))
    except TypeError:  # a string column against a number: no row matches
        return False


__all__ = ["Predicate", "WhereError", "parse_where"]
