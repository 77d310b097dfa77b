"""The supervisor's small, safe condition language (never ``eval``).

A condition is an expression over station variables: ``station.fault``,
``station.state == "fault"``, ``insp1.cycle_time_s > 5 and not station.busy``.
``station`` is the station whose change is being analysed; other stations are named
directly. Allowed: ``and``, ``or``, ``not``, comparisons (``== != < <= > >=``, ``in`` over a
literal list), ``+ - * /``, numbers, strings, ``true``/``false`` (or ``True``/``False``).
Python's parser reads the text; only those node types are accepted, and the tree is
walked by :func:`evaluate`, so nothing else can run.
"""

from __future__ import annotations

import ast
import operator
from collections.abc import Mapping, Sequence
from typing import Any

_COMPARE = {
    ast.Eq: operator.eq,
    ast.NotEq: operator.ne,
    ast.Lt: operator.lt,
    ast.LtE: operator.le,
    ast.Gt: operator.gt,
    ast.GtE: operator.ge,
}
_ARITH = {
    ast.Add: operator.add,
    ast.Sub: operator.sub,
    ast.Mult: operator.mul,
    ast.Div: operator.truediv,
}
_BOOL_NAMES = {"true": True, "false": False, "True": True, "False": False}


def compile_condition(text: str, stations: Sequence[str]) -> ast.Expression:
    """Parse and check a condition; ``ValueError`` naming what is not allowed."""
    if not isinstance(text, str) or not text.strip():
        raise ValueError("the condition is empty")
    try:
        tree = ast.parse(text, mode="eval")
    except SyntaxError as exc:
        raise ValueError(f"cannot parse {text!r} ({exc.msg})") from None
    known = {"station", *stations}
    for node in ast.walk(tree):
        if isinstance(node, ast.Attribute):
            if not isinstance(node.value, ast.Name) or node.value.id not in known:
                raise ValueError(f"{ast.unparse(node)!r}: only station.variable is allowed")
        elif isinstance(node, ast.Name):
            if node.id not in known and node.id not in _BOOL_NAMES:
                raise ValueError(f"unknown name {node.id!r}")
        elif isinstance(node, ast.Constant):
            if not isinstance(node.value, (int, float, str, bool)):
                raise ValueError(f"constant {node.value!r} is not allowed")
        elif isinstance(node, ast.Compare):
            if any(
                not (type(op) in _COMPARE or isinstance(op, (ast.In, ast.NotIn))) for op in node.ops
            ):
                raise ValueError("only == != < <= > >= in and not in compare")
        elif isinstance(node, ast.BinOp):
            if type(node.op) not in _ARITH:
                raise ValueError("only + - * / are allowed")
        elif isinstance(node, ast.UnaryOp):
            if not isinstance(node.op, (ast.Not, ast.USub)):
                raise ValueError("only not and unary minus are allowed")
        elif not isinstance(
            node,
            (
                ast.Expression,
                ast.BoolOp,
                ast.And,
                ast.Or,
                ast.Load,
                ast.List,
                ast.Tuple,
                *(_COMPARE),
                ast.In,
                ast.NotIn,
                *(_ARITH),
                ast.Not,
                ast.USub,
            ),
        ):
            raise ValueError(f"{type(node).__name__} is not allowed in a condition")
    for node in ast.walk(tree):
        if isinstance(node, ast.Name) and node.id in known:
            parent_ok = any(
                isinstance(p, ast.Attribute) and p.value is node for p in ast.walk(tree)
            )
            if not parent_ok:
                raise ValueError(f"{node.id!r} needs a variable: {node.id}.NAME")
    return tree


def evaluate(tree: ast.Expression, current: str, values: Mapping[str, Mapping[str, Any]]) -> bool:
    """The condition's truth with ``station`` bound to ``current``; a variable not (yet) known
    makes the condition false, never an error."""
    try:
        return bool(_eval(tree.body, current, values))
    except (KeyError, TypeError, ZeroDivisionError):
        return False


def _eval(node, current, values):
    if isinstance(node, ast.BoolOp):
        items = (_eval(v, current, values) for v in node.values)
        return all(items) if isinstance(node.op, ast.And) else any(items)
    if isinstance(node, ast.UnaryOp):
        v = _eval(node.operand, current, values)
        return (not v) if isinstance(node.op, ast.Not) else -v
    if isinstance(node, ast.Compare):
        left = _eval(node.left, current, values)
        for op, comp in zip(node.ops, node.comparators, strict=True):
            right = _eval(comp, current, values)
            if isinstance(op, ast.In):
                ok = left in right
            elif isinstance(op, ast.NotIn):
                ok = left not in right
            else:
                ok = _COMPARE[type(op)](left, right)
            if not ok:
                return False
            left = right
        return True
    if isinstance(node, ast.BinOp):
        return _ARITH[type(node.op)](
            _eval(node.left, current, values), _eval(node.right, current, values)
        )
    if isinstance(node, ast.Attribute):
        station = current if node.value.id == "station" else node.value.id
        return values[station][node.attr]
    if isinstance(node, ast.Name):
        return _BOOL_NAMES[node.id]
    if isinstance(node, ast.Constant):
        return node.value
    if isinstance(node, (ast.List, ast.Tuple)):
        return [_eval(e, current, values) for e in node.elts]
    raise TypeError(type(node).__name__)
