"""The expression language of a declaration, read without executing anything.

A declaration's ``rhs``, ``inertia`` and ``delta`` are strings such as
``"u - B*v - Af*Sf(v) + dn"``. They used to go to ``sympy.sympify``, which evaluates its
input as Python: a declaration file could run ``os.system``. Here the text is only parsed
(``ast.parse`` builds a syntax tree and runs nothing) and the sympy expression is built
from the tree node by node; any node that is not in the language below is refused.

The language:

- numbers: integer and decimal literals (``2``, ``0.5``, ``1e-3``), finite;
- names: the declared states, parameters, constants, the input and ``t``; ``pi`` and ``E``;
- arithmetic: ``+ - * / **`` and unary ``+ -``; ``^`` is read as ``**`` (as sympify did);
- calls: the declared functions (``System.functions``, e.g. ``Sf``) and the elementary
  functions ``sin cos tan asin acos atan sinh cosh tanh exp log sqrt``, with positional
  arguments that are expressions.

Everything else -- attribute access, subscripts, calls of other names, names that begin
and end with ``__``, strings, lambda, comprehensions, comparisons, conditionals,
assignment, imports -- is refused with a one-line ExpressionError. The text is at most
MAX_LENGTH characters, and an exact power of exact numbers at most MAX_POWER_BITS bits, so
neither parsing nor building can run away.
"""

from __future__ import annotations

import ast
import math
from typing import Callable, Mapping

import sympy as sp

MAX_LENGTH = 10_000
MAX_POWER_BITS = 10_000

ELEMENTARY = {"sin": sp.sin, "cos": sp.cos, "tan": sp.tan, "asin": sp.asin, "acos": sp.acos,
              "atan": sp.atan, "sinh": sp.sinh, "cosh": sp.cosh, "tanh": sp.tanh, "exp": sp.exp,
              "log": sp.log, "sqrt": sp.sqrt}
CONSTANTS = {"pi": sp.pi, "E": sp.E}

_BINARY = {ast.Add: lambda a, b: a + b, ast.Sub: lambda a, b: a - b, ast.Mult: lambda a, b: a * b,
           ast.Div: lambda a, b: a / b, ast.Pow: None}      # None: _power
_UNARY = {ast.UAdd: lambda a: a, ast.USub: lambda a: -a}

# what a refused node is, in the words of the message
_REFUSED = {ast.Attribute: "attribute access", ast.Subscript: "indexing", ast.Lambda: "lambda",
            ast.ListComp: "a comprehension", ast.SetComp: "a comprehension",
            ast.DictComp: "a comprehension", ast.GeneratorExp: "a comprehension",
            ast.Compare: "a comparison", ast.BoolOp: "and/or", ast.IfExp: "a conditional",
            ast.JoinedStr: "an f-string", ast.NamedExpr: "an assignment (:=)",
            ast.List: "a list", ast.Tuple: "a tuple", ast.Dict: "a dict", ast.Set: "a set",
            ast.Starred: "unpacking (*)", ast.Await: "await", ast.Yield: "yield",
            ast.YieldFrom: "yield"}


class ExpressionError(ValueError):
    """An expression outside the declaration language; the message says what and what is allowed."""


def parse_expression(text: str, names: Mapping[str, sp.Basic],
                     functions: Mapping[str, Callable]) -> sp.Expr:
    """The sympy expression of ``text``. ``names``: declared name -> sympy object;
    ``functions``: declared function name -> callable(sympy args) -> sympy expression."""
    if not isinstance(text, str):
        raise ExpressionError(f"expected an expression as a string, got {type(text).__name__}")
    if len(text) > MAX_LENGTH:
        raise ExpressionError(f"an expression of {len(text)} characters is too long; at most {MAX_LENGTH}")
    try:
        # ^ is a power with the precedence of ** (sympify's convert_xor); strings are refused,
        # so no ^ can stand for anything else
        tree = ast.parse(text.strip().replace("^", "**"), mode="eval")
    except SyntaxError as exc:
        raise ExpressionError(f"not an expression ({exc.msg}); {_allowed(names, functions)}") from None
    except (ValueError, RecursionError, MemoryError):
        raise ExpressionError(f"not an expression that can be read; {_allowed(names, functions)}") from None
    try:
        return _Builder(names, functions).build(tree.body)
    except RecursionError:
        raise ExpressionError("nested too deeply") from None


def _allowed(names, functions) -> str:
    fns = ", ".join(list(functions) + list(ELEMENTARY))
    return (f"allowed: numbers, + - * / ** and the names {', '.join(list(names) + list(CONSTANTS))}"
            f" and calls of {fns}")


class _Builder:
    def __init__(self, names, functions):
        self.names = names
        self.functions = functions

    def refuse(self, what: str):
        raise ExpressionError(f"{what} is not allowed; {_allowed(self.names, self.functions)}")

    def build(self, node: ast.AST) -> sp.Basic:
        if isinstance(node, ast.Constant):
            return self.number(node.value)
        if isinstance(node, ast.Name):
            return self.name(node.id)
        if isinstance(node, ast.BinOp) and type(node.op) in _BINARY:
            left, right = self.build(node.left), self.build(node.right)
            op = _BINARY[type(node.op)]
            return _power(left, right) if op is None else op(left, right)
        if isinstance(node, ast.UnaryOp) and type(node.op) in _UNARY:
            return _UNARY[type(node.op)](self.build(node.operand))
        if isinstance(node, ast.Call):
            return self.call(node)
        if isinstance(node, (ast.BinOp, ast.UnaryOp)):
            self.refuse(f"the operator {type(node.op).__name__}")
        self.refuse(_REFUSED.get(type(node), f"a {type(node).__name__} node"))

    def number(self, value) -> sp.Basic:
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            self.refuse("a string" if isinstance(value, (str, bytes)) else f"the constant {value!r:.40}")
        if isinstance(value, float):
            if not math.isfinite(value):
                self.refuse("a number that is not finite")
            return sp.Float(value)
        return sp.Integer(value)

    def name(self, name: str) -> sp.Basic:
        if name.startswith("__") or name.endswith("__"):
            self.refuse(f"the dunder name {name[:40]}")
        if name in self.names:
            return self.names[name]
        if name in CONSTANTS:
            return CONSTANTS[name]
        if name in self.functions or name in ELEMENTARY:
            self.refuse(f"the function {name} without a call")
        self.refuse(f"the unknown name {name[:40]}")

    def call(self, node: ast.Call) -> sp.Basic:
        if not isinstance(node.func, ast.Name):
            self.refuse("a call of anything but a function name" if not isinstance(node.func, ast.Attribute)
                        else "attribute access")
        fname = node.func.id
        if fname.startswith("__") or fname.endswith("__"):
            self.refuse(f"the dunder name {fname[:40]}")
        fn = self.functions.get(fname) or ELEMENTARY.get(fname)
        if fn is None:
            self.refuse(f"a call of {fname[:40]}, which is not a declared function")
        if node.keywords:
            self.refuse(f"a keyword argument in {fname}(...)")
        args = [self.build(a) for a in node.args]
        if fname in ELEMENTARY and fname not in self.functions and len(args) != 1:
            raise ExpressionError(f"{fname} takes one argument, got {len(args)}")
        try:
            out = fn(*args)
        except (TypeError, ValueError) as exc:
            raise ExpressionError(f"{fname}({', '.join(map(str, args))[:80]}): {str(exc)[:120]}") from None
        if not isinstance(out, sp.Basic):
            raise ExpressionError(f"{fname}(...) gave {type(out).__name__}, not a sympy expression")
        return out


def _power(base: sp.Basic, exponent: sp.Basic) -> sp.Basic:
    """``base ** exponent``, refusing an exact power too large to compute (2**10**10)."""
    if isinstance(base, sp.Rational) and isinstance(exponent, sp.Rational) and base not in (0, 1, -1):
        bits = max(int(base.p).bit_length(), int(base.q).bit_length())
        if abs(exponent) * bits > MAX_POWER_BITS:
            raise ExpressionError(f"the power {str(base)[:40]}**{str(exponent)[:40]} is too large "
                                  f"(more than {MAX_POWER_BITS} bits)")
    return base ** exponent
