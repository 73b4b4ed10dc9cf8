"""Declaration of a SISO system in the semi-strict feedback form (1) of the paper.

Each channel i = 1..n is written as the user would write the physics, in *force form*:

    m_i * x_i' = rhs_i(x_1..x_{i+1}, t, theta),      x_{n+1} = u            (form 1)

with ``rhs_i = b_i x_{i+1} + f0_i(x_bar_i, t) + phi_i(x_bar_i, t)' theta`` (+ Delta_i).
``m_i`` (the "inertia" of the channel) and the input gain ``b_i`` are each either a known
number or one unknown parameter of theta_b (not both unknown: then only their ratio is
identifiable). The paper's form (1) is the case m_i = 1 with b_i unknown ("b-form");
ref. [10]'s "improved estimation model" of the motor is the case m_i = M unknown, b_i = 1
("force form"), which keeps every physical parameter linear. Both are accepted; see
derive.py for how the recursion of Lemma 2 treats each.

The declaration is parsed once with sympy: ``b_i = d rhs_i / d x_{i+1}``, ``phi_i =
d rest / d theta``, ``f0_i = rest(theta = 0)``, and the structure of (1) is checked
(strict feedback: rhs_i must not depend on x_{i+2}..x_n or u; linear in theta;
Assumption 1: bounds with lo < hi, gains of known sign).

A state is obtained at run time by one of three sensors:
  ``position`` -- the encoder (x_1 only);
  ``difference`` -- backward difference + low-pass of the previous state (a kinematic
                   channel x_{j-1}' = x_j; the desired signal is filtered the same way);
  ``reported`` -- the drive's second measurement (e.g. CiA 402 "force actual" 0x6077),
                  x_j = reported / reported_gain (force actual = Kf * current).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Callable, Mapping

import sympy as sp


class DeclarationError(ValueError):
    """A system declaration that is not of the form (1); the message names the item."""


@dataclass(frozen=True)
class Parameter:
    """One unknown of theta_b with its known bounds (Assumption 1) and initial estimate."""
    name: str
    lo: float
    hi: float
    initial: float
    unit: str = ""


@dataclass(frozen=True)
class Channel:
    """``inertia * state' = rhs``; ``delta`` bounds |Delta_i| (Assumption 2, delta_i d_i with d_i <= 1)."""
    state: str
    rhs: str
    inertia: str | float = 1.0
    sensor: str = "difference"          # position | difference | reported
    reported_gain: float = 1.0          # reported value = reported_gain * state
    delta: str | float = 0.0


@dataclass(frozen=True)
class System:
    name: str
    channels: tuple[Channel, ...]
    parameters: tuple[Parameter, ...]
    input: str = "u"
    constants: Mapping[str, float] = field(default_factory=dict)
    # name -> callable(sympy expr) -> sympy expr, e.g. {"Sf": lambda v: sp.tanh(v / 1e-3)}
    functions: Mapping[str, Callable] = field(default_factory=dict)
    gate_state: int | None = None       # 1-based state whose |filtered value| gates adaptation

    @property
    def n(self) -> int:
        return len(self.channels)

    @property
    def parameter_names(self) -> tuple[str, ...]:
        return tuple(p.name for p in self.parameters)


@dataclass
class ParsedChannel:
    inertia: sp.Expr      # number or a theta symbol
    gain: sp.Expr         # b_i: number or a theta symbol
    rest: sp.Expr         # f0_i + phi_i' theta
    f0: sp.Expr
    phi: list             # d rest / d theta_j, one per parameter
    delta: sp.Expr


@dataclass
class ParsedSystem:
    system: System
    x: list               # state symbols x_1..x_n
    u: sp.Symbol
    t: sp.Symbol
    theta: list           # parameter symbols (theta_b)
    constants: dict       # constant symbol -> float, bound at compile time (exact floats)
    channels: list


def parse(system: System) -> ParsedSystem:
    """Parse and check a declaration: the structure of form (1) and Assumption 1."""
    n = system.n
    if n < 1:
        raise DeclarationError(f"{system.name}: needs at least one channel")
    names = [c.state for c in system.channels]
    pnames = list(system.parameter_names)
    reserved = set(names) | set(pnames) | {system.input, "t"} | set(system.constants) | set(system.functions)
    if len(reserved) != len(names) + len(pnames) + 2 + len(system.constants) + len(system.functions):
        raise DeclarationError(f"{system.name}: state, parameter, constant and function names must be distinct")
    x = [sp.Symbol(s, real=True) for s in names]
    u = sp.Symbol(system.input, real=True)
    t = sp.Symbol("t", real=True)
    theta = [sp.Symbol(p, real=True) for p in pnames]
    consts = {sp.Symbol(k, real=True): float(v) for k, v in system.constants.items()}
    local = {s.name: s for s in x + theta + [u, t] + list(consts)}
    for fname, fn in system.functions.items():
        local[fname] = _as_sympy_function(fname, fn)
    for p in system.parameters:
        if not p.lo < p.hi:
            raise DeclarationError(f"{system.name}.parameters.{p.name}: need lo < hi, got [{p.lo:g}, {p.hi:g}]")
        if not p.lo <= p.initial <= p.hi:
            raise DeclarationError(f"{system.name}.parameters.{p.name}: initial {p.initial:g} outside "
                                   f"[{p.lo:g}, {p.hi:g}] (Assumption 1)")
    bounds = {s: (p.lo, p.hi) for s, p in zip(theta, system.parameters)}
    parsed = []
    for i, ch in enumerate(system.channels):
        where = f"{system.name}.channels[{i}] ({ch.state})"
        nxt = x[i + 1] if i + 1 < n else u
        later = set(x[i + 2:]) | ({u} if i + 1 < n else set())
        rhs = _sympify(ch.rhs, local, where + ".rhs")
        inertia = _sympify(ch.inertia, local, where + ".inertia")
        delta = _sympify(ch.delta, local, where + ".delta")
        allowed = set(x) | set(theta) | {u, t} | set(consts)
        for label, e in (("rhs", rhs), ("inertia", inertia), ("delta", delta)):
            unknown = e.free_symbols - allowed
            if unknown:
                raise DeclarationError(f"{where}.{label}: unknown name(s) {sorted(map(str, unknown))}")
        if rhs.free_symbols & later:
            raise DeclarationError(f"{where}.rhs: depends on {sorted(map(str, rhs.free_symbols & later))}; "
                                   f"the form (1) allows x_1..x_{i + 2} only (strict feedback)")
        gain = sp.expand(sp.diff(rhs, nxt))
        rest = sp.expand(rhs - gain * nxt)
        if nxt in rest.free_symbols or gain.free_symbols - set(theta) - set(consts):
            raise DeclarationError(f"{where}.rhs: must be b * {nxt} + f0 + phi' theta with b a number or "
                                   f"one parameter; got b = {gain}")
        for label, g in (("input gain b", gain), ("inertia", inertia)):
            if g.free_symbols - set(theta) - set(consts) or (g.free_symbols & set(theta) and g not in theta):
                raise DeclarationError(f"{where}: {label} must be a number or one parameter, got {g}")
            sign_ok = (bounds[g][0] > 0) if g in theta else float(g.subs(consts)) > 0
            if not sign_ok:
                raise DeclarationError(f"{where}: {label} {g} must be positive on its bounds "
                                       f"(known sign, Assumption 1)")
        if gain in theta and inertia in theta:
            raise DeclarationError(f"{where}: inertia and input gain both unknown; only their ratio "
                                   f"is identifiable -- divide the channel by one of them")
        phi = [sp.diff(rest, th) for th in theta]
        if any(sp.diff(p, th) != 0 for p in phi for th in theta):
            raise DeclarationError(f"{where}.rhs: not linear in the parameters")
        f0 = sp.expand(rest.subs({th: 0 for th in theta}))
        if ch.sensor not in ("position", "difference", "reported"):
            raise DeclarationError(f"{where}.sensor: {ch.sensor!r}; choose position, difference or reported")
        if (ch.sensor == "position") != (i == 0):
            raise DeclarationError(f"{where}.sensor: the encoder measures x_1 only")
        if ch.sensor == "difference":
            prev = parsed[i - 1]
            if not (prev.gain == 1 and prev.inertia == 1 and prev.rest == 0):
                raise DeclarationError(f"{where}.sensor: difference needs the kinematic channel "
                                       f"{names[i - 1]}' = {ch.state}")
        parsed.append(ParsedChannel(inertia, gain, rest, f0, phi, delta))
    if system.gate_state is not None and not 1 <= system.gate_state <= n:
        raise DeclarationError(f"{system.name}.gate_state: {system.gate_state} is not a state index 1..{n}")
    return ParsedSystem(system, x, u, t, theta, consts, parsed)


def _as_sympy_function(name, fn):
    if isinstance(fn, sp.FunctionClass):
        return fn
    return lambda *args: fn(*args)


def _sympify(value, local, where):
    if isinstance(value, sp.Basic):
        return value
    if isinstance(value, (int, float)) and not isinstance(value, bool):
        # Integers stay exact (sympy 1.13+: Float(1) != 1), so a unit inertia is recognised.
        return sp.Integer(int(value)) if float(value).is_integer() else sp.Float(value)
    try:
        return sp.sympify(value, locals=local)
    except (sp.SympifyError, SyntaxError, TypeError) as exc:
        raise DeclarationError(f"{where}: cannot read {value!r} ({exc})") from None


def from_dict(data: Mapping, functions: Mapping[str, Callable] | None = None) -> System:
    """A declaration from plain YAML data (simple cases: expressions as strings)."""
    try:
        channels = tuple(Channel(**c) for c in data["channels"])
        params = tuple(Parameter(**p) for p in data["parameters"])
    except (KeyError, TypeError) as exc:
        raise DeclarationError(f"{data.get('name', 'system')}: {exc}") from None
    return System(name=data.get("name", "system"), channels=channels, parameters=params,
                  input=data.get("input", "u"), constants=dict(data.get("constants", {})),
                  functions=dict(functions or {}), gate_state=data.get("gate_state"))
