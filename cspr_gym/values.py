"""Values typed on a command line (`--set KEY=VALUE`, `--grid KEY=V1,V2`), read one way everywhere."""

from __future__ import annotations

import ast
import math
import operator

_OPS = {ast.Add: operator.add, ast.Sub: operator.sub, ast.Mult: operator.mul,
        ast.Div: operator.truediv, ast.Pow: operator.pow, ast.USub: operator.neg,
        ast.UAdd: operator.pos}


def _arithmetic(text: str):
    """A number or an arithmetic expression in pi (pi/4, 2*pi/3, 1e-4), else None. Whole
    numbers stay int (n_steps=256), anything with a fraction or pi is a float."""
    def ev(node):
        if isinstance(node, ast.Constant) and isinstance(node.value, (int, float)) and not isinstance(node.value, bool):
            return node.value
        if isinstance(node, ast.Name) and node.id == "pi":
            return math.pi
        if isinstance(node, ast.BinOp) and type(node.op) in _OPS:
            return _OPS[type(node.op)](ev(node.left), ev(node.right))
        if isinstance(node, ast.UnaryOp) and type(node.op) in _OPS:
            return _OPS[type(node.op)](ev(node.operand))
        raise ValueError
    try:
        return ev(ast.parse(text, mode="eval").body)
    except (SyntaxError, ValueError, ZeroDivisionError, OverflowError, TypeError, RecursionError):
        if text.lower() in ("nan", "inf", "-inf", "+inf"):
            return float(text)
        return None


def read_value(text: str):
    """A command-line value: a number (or an expression in pi), else YAML (true, false, null,
    [64, 64], a word as a string)."""
    import yaml

    text = text.strip()
    number = _arithmetic(text)
    if number is not None:
        return number
    try:
        return yaml.safe_load(text)
    except yaml.YAMLError as e:
        raise ValueError(f"cannot read the value {text!r}: {e}") from None


def parse_sets(items: list[str] | None, option: str = "--set") -> dict:
    """KEY=VALUE pairs as a dict, each VALUE read by read_value."""
    out = {}
    for item in items or []:
        key, sep, value = item.partition("=")
        if not sep or not key.strip():
            raise ValueError(f"{option} expects KEY=VALUE; got {item!r}")
        out[key.strip()] = read_value(value)
    return out
