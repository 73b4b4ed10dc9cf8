"""The derived design's functions as Python source that numba compiles, generated once.

sympy's Python code printer (through ``lambdify(modules="math", cse=True)``) writes each
function as straight-line arithmetic over floats after common subexpression elimination,
calling only ``math``'s elementary functions; small integer powers are written as products
(``_ProductPowers``: the one operation CPython and numba evaluate differently). Here that text is kept: the constants of the declaration and
the bound gains become module-level assignments of exact float literals (``repr`` of a float
reads back as the same float), and the functions of one design are gathered into one module
source (``DesignSource``). The scalar derived controller runs the functions exec'd from that
source; the batch side (``batch/derived.py``) compiles the very same source with numba, so
the two paths evaluate the same code.

A function that returns several values returns a list, as the printer writes it (numba
compiles a list of floats). Names are the declaration's, which ``system.parse`` restricts to
plain identifiers, so the source holds nothing but numbers, names and arithmetic.
"""

from __future__ import annotations

import hashlib
import inspect
import math
from dataclasses import dataclass, field

import sympy as sp
from sympy.printing.precedence import PRECEDENCE
from sympy.printing.pycode import PythonCodePrinter

PREAMBLE = "from math import *\n"
_MAX_PRODUCT = 8      # integer powers up to this are written as products


class _ProductPowers(PythonCodePrinter):
    """Python's printer, with x**k for a small integer k written as the product x*x*...: CPython
    computes float ** int with the C library's pow, which misses the correctly rounded
    product in the last bit for about one x in a thousand (x**2 != x*x), while numba multiplies.
    Written as products, both evaluate the same IEEE operations."""

    def _print_Pow(self, expr, rational=False):
        b, e = expr.base, expr.exp
        if e.is_Integer and 2 <= abs(int(e)) <= _MAX_PRODUCT:
            base = self.parenthesize(b, PRECEDENCE["Mul"])
            product = "*".join([base] * abs(int(e)))
            return f"({product})" if e > 0 else f"(1/({product}))"
        return super()._print_Pow(expr, rational=rational)


def function_source(name: str, args, exprs, namespace) -> str:
    """The source of ``def name(args): ...`` computing ``exprs`` (a list: returns a list), with
    the names of ``namespace`` (name -> float) free in it."""
    printer = _ProductPowers({"fully_qualified_modules": False, "inline": True, "allow_unknown_functions": True,
                              "user_functions": {k: k for k in namespace}})
    fn = sp.lambdify(args, exprs, modules=[dict(namespace), "math"], cse=True, printer=printer)
    text = inspect.getsource(fn)
    head, _, body = text.partition("(")
    if not head.startswith("def "):
        raise ValueError(f"sympy's printer wrote {head[:40]!r}, not a function definition")
    return f"def {name}(" + body


def constants_source(namespace) -> str:
    """Module-level assignments of the constants, as exact float literals."""
    lines = []
    for key in sorted(namespace):
        value = float(namespace[key])
        if not math.isfinite(value):
            raise ValueError(f"constant {key} = {value} is not finite")
        lines.append(f"{key} = {value!r}")
    return "\n".join(lines) + ("\n" if lines else "")


@dataclass
class DesignSource:
    """The generated functions of one design: their source, and the same functions exec'd."""
    constants: dict = field(default_factory=dict)      # name -> float, shared by every function
    functions: dict = field(default_factory=dict)      # name -> source of its def

    def add(self, name: str, args, exprs, namespace) -> object:
        """Generate ``name`` and return it as a Python function (exec'd from the module source)."""
        for key, value in namespace.items():
            if key in self.constants and self.constants[key] != float(value):
                raise ValueError(f"constant {key}: two values in one design ({self.constants[key]!r}, {value!r})")
            self.constants[key] = float(value)
        self.functions[name] = function_source(name, args, exprs, namespace)
        return self.load()[name]

    def add_text(self, name: str, source: str) -> None:
        """Add ``def name(...)`` already written as source (straight-line arithmetic the caller
        generated, e.g. rls.py's written-out least-squares step)."""
        if not source.startswith(f"def {name}("):
            raise ValueError(f"source for {name} does not define {name}")
        self.functions[name] = source

    def text(self) -> str:
        """The whole module: the math names, the constants, every function."""
        return PREAMBLE + constants_source(self.constants) + "\n\n" + "\n\n".join(
            self.functions[k] for k in sorted(self.functions))

    def digest(self) -> str:
        return hashlib.sha256(self.text().encode()).hexdigest()[:20]

    def load(self) -> dict:
        """The module's namespace after exec'ing its source (functions by name)."""
        namespace: dict = {}
        exec(compile(self.text(), f"<derived design {self.digest()}>", "exec"), namespace)  # noqa: S102
        return namespace
