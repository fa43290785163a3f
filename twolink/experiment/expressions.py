"""The arithmetic evaluator of spec values: an angle as a number or a small expression in ``pi``.

What it accepts: ints and floats, the name ``pi``, the binary operators ``+ - * / **``, unary
``+`` and ``-``, and parentheses (``pi - 0.5``, ``-2*pi/3``, ``(pi/2)**2``), in at most
`MAX_EXPRESSION_LENGTH` characters, with a finite real result.

What it refuses (a ``ValueError`` with one line saying why): booleans, strings that are not
such an expression, any other name (``e``, ``tau``, ``x``), calls (``sin(1)``), attributes,
subscripts, comparisons and every other Python syntax, division by zero, a complex result
(``(-1)**0.5``), an overflow or a nesting too deep to evaluate, and a non-finite result. The text
is parsed with ``ast.parse`` and its tree walked node by node; nothing is ever passed to ``eval``.
"""

from __future__ import annotations

import ast
import math
import operator
from typing import Any

__all__ = ["MAX_EXPRESSION_LENGTH", "parse_angle"]

#: Longest expression accepted [characters].
MAX_EXPRESSION_LENGTH = 200
_BINARY_OPS = {
    ast.Add: operator.add,
    ast.Sub: operator.sub,
    ast.Mult: operator.mul,
    ast.Div: operator.truediv,
    ast.Pow: operator.pow,
}
_UNARY_OPS = {ast.USub: operator.neg, ast.UAdd: operator.pos}
_ALLOWED = "numbers, pi, + - * / ** and parentheses"


def _eval_node(node: ast.AST) -> float:
    if isinstance(node, ast.Expression):
        return _eval_node(node.body)
    if isinstance(node, ast.Constant):
        if isinstance(node.value, bool) or not isinstance(node.value, (int, float)):
            raise ValueError(f"{node.value!r} is not a number")
        return float(node.value)
    if isinstance(node, ast.Name):
        if node.id == "pi":
            return math.pi
        raise ValueError(f"unknown name {node.id!r} (only 'pi' is allowed)")
    if isinstance(node, ast.BinOp) and type(node.op) in _BINARY_OPS:
        result = _BINARY_OPS[type(node.op)](_eval_node(node.left), _eval_node(node.right))
        if isinstance(result, complex):
            raise ValueError("the result is not a real number")
        return result
    if isinstance(node, ast.UnaryOp) and type(node.op) in _UNARY_OPS:
        return _UNARY_OPS[type(node.op)](_eval_node(node.operand))
    raise ValueError(f"{type(node).__name__} is not allowed; use only {_ALLOWED}")


def parse_angle(value: Any) -> float:
    """Evaluate an angle given as a number or an expression in ``pi`` [rad].

    Parameters
    ----------
    value : float, int or str
        A number, or an expression made of numbers, ``pi``, ``+ - * / **``, unary
        minus and parentheses, e.g. ``"pi - 0.5"``. Nothing else is accepted; the
        expression is evaluated by walking its AST, never with ``eval``.

    Returns
    -------
    float
        The finite value [rad].

    Raises
    ------
    ValueError
        For any other input, a malformed expression, or a non-finite result.
    """
    if isinstance(value, bool):
        raise ValueError(f"must be an angle (number or expression in pi), got {value!r}")
    if isinstance(value, (int, float)):
        result = float(value)
    elif isinstance(value, str):
        text = value.strip()
        if not text:
            raise ValueError("empty angle expression")
        if len(text) > MAX_EXPRESSION_LENGTH:
            raise ValueError(f"angle expression longer than {MAX_EXPRESSION_LENGTH} characters")
        try:
            tree = ast.parse(text, mode="eval")
        except SyntaxError:
            raise ValueError(f"invalid angle expression {text!r}: use only {_ALLOWED}") from None
        try:
            result = _eval_node(tree)
        except ValueError as exc:
            raise ValueError(f"invalid angle expression {text!r}: {exc}") from None
        except ZeroDivisionError:
            raise ValueError(f"invalid angle expression {text!r}: division by zero") from None
        except (OverflowError, RecursionError, MemoryError):
            raise ValueError(f"invalid angle expression {text!r}: too large or too deep") from None
    else:
        raise ValueError(
            f"must be an angle (number or expression in pi), got {type(value).__name__}"
        )
    if not math.isfinite(result):
        raise ValueError(f"angle must be finite (got {result})")
    return result
