"""Values typed on a command line (`--set KEY=VALUE`, `--grid KEY=V1,V2`), read one way everywhere."""

from __future__ import annotations

import ast
import math
import operator

import yaml


class _NoAliasLoader(yaml.SafeLoader):
    """yaml.SafeLoader without anchors and aliases: a chain of aliases (a "billion laughs")
    stands for more data than any machine holds, and a config never needs one."""

    def compose_node(self, parent, index):
        if self.check_event(yaml.AliasEvent):
            event = self.peek_event()
            raise yaml.composer.ComposerError(None, None, f"the alias *{event.anchor} is not allowed in a config "
                                              "(write the value out; anchors and aliases are refused)",
                                              event.start_mark)
        return super().compose_node(parent, index)


MAX_YAML_DEPTH = 32  # nesting of a config (the project's own go 4 deep)


def check_yaml_depth(text: str, max_depth: int = MAX_YAML_DEPTH) -> None:
    """Refuse YAML nested deeper than max_depth, from its event stream: PyYAML's parser keeps
    its own stack, while its composer recurses, so a deep document would end in a RecursionError."""
    depth = 0
    for event in yaml.parse(text, Loader=yaml.SafeLoader):
        if isinstance(event, (yaml.MappingStartEvent, yaml.SequenceStartEvent)):
            depth += 1
            if depth > max_depth:
                raise yaml.YAMLError(f"nested more than {max_depth} levels deep (line {event.start_mark.line + 1})")
        elif isinstance(event, (yaml.MappingEndEvent, yaml.SequenceEndEvent)):
            depth -= 1


def read_yaml(text: str):
    """A config's YAML, as yaml.safe_load reads it but refusing aliases and nesting deeper than
    MAX_YAML_DEPTH."""
    check_yaml_depth(text)
    return yaml.load(text, Loader=_NoAliasLoader)  # noqa: S506 (a SafeLoader)


_OPS = {ast.Add: operator.add, ast.Sub: operator.sub, ast.Mult: operator.mul,
        ast.Div: operator.truediv, ast.Pow: operator.pow, ast.USub: operator.neg,
        ast.UAdd: operator.pos}


MAX_VALUE_CHARS = 1000  # a value typed on a command line
MAX_BITS = 1100  # whole numbers beyond 2**1100 are no parameter (floats end at 1.8e308)


class ValueTooLarge(ValueError):
    """An expression whose value would take unbounded time or memory to compute."""


def _binop(op, a, b):
    """a op b, refused before computing where a whole-number result would pass MAX_BITS."""
    if isinstance(a, int) and isinstance(b, int):
        if op is ast.Pow and b > 0 and abs(a) > 1 and b * math.log2(abs(a)) > MAX_BITS:
            raise ValueTooLarge
        if op is ast.Mult and a.bit_length() + b.bit_length() > MAX_BITS:
            raise ValueTooLarge
    result = _OPS[op](a, b)
    if isinstance(result, int) and result.bit_length() > MAX_BITS:
        raise ValueTooLarge
    return result


def _arithmetic(text: str):
    """A number or an arithmetic expression in pi (pi/4, 2*pi/3, 1e-4), else None. Whole
    numbers stay int (n_steps=256), anything with a fraction or pi is a float. An expression
    too large to compute (9**9**9) raises ValueTooLarge before the work is done."""
    def ev(node):
        if isinstance(node, ast.Constant) and isinstance(node.value, (int, float)) and not isinstance(node.value, bool):
            if isinstance(node.value, int) and node.value.bit_length() > MAX_BITS:
                raise ValueTooLarge
            return node.value
        if isinstance(node, ast.Name) and node.id == "pi":
            return math.pi
        if isinstance(node, ast.BinOp) and type(node.op) in _OPS:
            return _binop(type(node.op), ev(node.left), ev(node.right))
        if isinstance(node, ast.UnaryOp) and type(node.op) in _OPS:
            return _OPS[type(node.op)](ev(node.operand))
        raise ValueError
    try:
        return ev(ast.parse(text, mode="eval").body)
    except ValueTooLarge:
        raise ValueTooLarge(f"the value {text!r} is too large to compute (whole numbers up to 2**{MAX_BITS}, "
                            "floats up to 1.8e308)") from None
    except OverflowError:
        raise ValueTooLarge(f"the value {text!r} overflows a float (at most 1.8e308)") from None
    except (SyntaxError, ValueError, ZeroDivisionError, TypeError, RecursionError, MemoryError):
        if text.lower() in ("nan", "inf", "-inf", "+inf"):
            return float(text)
        return None


def read_value(text: str):
    """A command-line value: a number (or an expression in pi), else YAML (true, false, null,
    [64, 64], a word as a string)."""
    text = text.strip()
    if len(text) > MAX_VALUE_CHARS:
        raise ValueError(f"the value {text[:60]!r}... is {len(text)} characters long; at most {MAX_VALUE_CHARS}")
    number = _arithmetic(text)
    if number is not None:
        return number
    try:
        return read_yaml(text)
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
