"""Interval arithmetic over the sympy expressions of a derived design, vectorised over boxes.

``enclose(exprs, env)`` gives, for each expression, arrays (lo, hi) such that the value of
the expression at every point of the box ``env`` (symbol -> (lo, hi), scalars or arrays of
one shape: one box per entry) lies in [lo, hi]. This is the natural interval extension:
each node of the expression tree is replaced by the smallest interval holding its operation
over its operands' intervals, so the result encloses the range (inclusion isotone: a
smaller box never gives a wider interval) though it may be wider than the range, since
each occurrence of a symbol is taken independently. Every result is widened outward by a
few ulps, so floating-point rounding cannot make it exclude a value.

The language is what a declaration can write (control/general/expr.py) and what
sympy.diff makes of it: numbers, symbols, +, *, powers with a numeric exponent, and the
elementary functions. A node outside it raises ``IntervalError`` (the caller says the
bound is not over the box), never a silent guess.

Why not ``mpmath.iv``: it evaluates one box at a time in Python multiprecision; a bound
over the trajectory needs a few hundred boxes (one per time segment) at every step of a
fixed-point iteration, which numpy arrays do in one pass over the tree.
"""

from __future__ import annotations

import numpy as np
import sympy as sp

_ULP = 4.0 * np.finfo(float).eps           # a few ulps of relative slack per operation
_TINY = 1e-300


class IntervalError(ValueError):
    """An expression node the interval extension does not cover."""


def _out(lo, hi):
    lo = np.asarray(lo, dtype=float)
    hi = np.asarray(hi, dtype=float)
    lo = np.where(np.isnan(lo), -np.inf, lo)
    hi = np.where(np.isnan(hi), np.inf, hi)
    return lo - np.abs(lo) * _ULP - _TINY, hi + np.abs(hi) * _ULP + _TINY


def _point(v: float):
    return _out(v, v)


def _add(a, b):
    return _out(a[0] + b[0], a[1] + b[1])


def _mul(a, b):
    with np.errstate(invalid="ignore"):
        p = np.stack(np.broadcast_arrays(a[0] * b[0], a[0] * b[1], a[1] * b[0], a[1] * b[1]))
    # 0 * inf is nan: an unbounded operand makes the product unbounded
    bad = np.isnan(p)
    return _out(np.where(bad, -np.inf, p).min(axis=0), np.where(bad, np.inf, p).max(axis=0))


def _reciprocal(a):
    lo, hi = a
    spans_zero = (lo <= 0.0) & (hi >= 0.0)
    with np.errstate(divide="ignore"):
        r_lo, r_hi = 1.0 / hi, 1.0 / lo
    return _out(np.where(spans_zero, -np.inf, r_lo), np.where(spans_zero, np.inf, r_hi))


def _int_power(a, n: int):
    if n == 0:
        return _point(1.0)
    if n < 0:
        return _reciprocal(_int_power(a, -n))
    lo, hi = a
    if n % 2:
        return _out(lo ** n, hi ** n)
    low = np.where(lo > 0.0, lo ** n, np.where(hi < 0.0, hi ** n, 0.0))
    return _out(low, np.maximum(lo ** n, hi ** n))


def _power(a, e: float):
    """x**e for a non-integer e: defined for x >= 0 (a box reaching below 0 is refused)."""
    lo, hi = a
    if np.any(lo < 0.0):
        raise IntervalError(f"a power {e} of an interval that reaches below zero")
    if e > 0:
        return _out(lo ** e, hi ** e)
    with np.errstate(divide="ignore"):
        return _out(hi ** e, lo ** e)


def _increasing(fn):
    return lambda a: _out(fn(a[0]), fn(a[1]))


def _abs(a):
    lo, hi = a
    low = np.where(lo > 0.0, lo, np.where(hi < 0.0, -hi, 0.0))
    return _out(low, np.maximum(np.abs(lo), np.abs(hi)))


def _cosh(a):
    lo, hi = a
    low = np.where(lo > 0.0, np.cosh(lo), np.where(hi < 0.0, np.cosh(hi), 1.0))
    return _out(low, np.maximum(np.cosh(lo), np.cosh(hi)))


def _bounded_by_one(a):
    one = np.ones(np.broadcast(a[0], a[1]).shape)
    return _out(-one, one)


def _log(a):
    if np.any(a[0] <= 0.0):
        raise IntervalError("log of an interval that reaches zero or below")
    return _out(np.log(a[0]), np.log(a[1]))


_FUNCTIONS = {sp.tanh: _increasing(np.tanh), sp.atan: _increasing(np.arctan),
              sp.exp: _increasing(np.exp), sp.sinh: _increasing(np.sinh), sp.asin: _increasing(np.arcsin),
              sp.cosh: _cosh, sp.Abs: _abs, sp.sin: _bounded_by_one, sp.cos: _bounded_by_one,
              sp.log: _log}


def enclose(exprs, env: dict) -> list:
    """[(lo, hi)] enclosing each of ``exprs`` over the box ``env`` (see the module docstring)."""
    box = {s: _out(*v) for s, v in env.items()}
    memo: dict = {}

    def ev(node):
        got = memo.get(node)
        if got is not None:
            return got
        if node.is_Symbol:
            if node not in box:
                raise IntervalError(f"no interval for the symbol {node}")
            out = box[node]
        elif node.is_Number or node.is_NumberSymbol:
            out = _point(float(node))
        elif node.is_Add:
            out = ev(node.args[0])
            for arg in node.args[1:]:
                out = _add(out, ev(arg))
        elif node.is_Mul:
            out = ev(node.args[0])
            for arg in node.args[1:]:
                out = _mul(out, ev(arg))
        elif node.is_Pow:
            base, e = node.args
            if not e.is_Number:
                raise IntervalError(f"a power with a symbolic exponent ({e})")
            if e.is_Integer:
                out = _int_power(ev(base), int(e))
            else:
                out = _power(ev(base), float(e))
        elif node.func in _FUNCTIONS and len(node.args) == 1:
            out = _FUNCTIONS[node.func](ev(node.args[0]))
        else:
            raise IntervalError(f"no interval extension for {node.func.__name__}")
        memo[node] = out
        return out

    return [ev(sp.sympify(e)) for e in exprs]


def magnitude(interval) -> np.ndarray:
    """sup |v| over an interval (lo, hi)."""
    return np.maximum(np.abs(interval[0]), np.abs(interval[1]))
