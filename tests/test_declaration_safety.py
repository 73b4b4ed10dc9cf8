"""No code from data: declaration expressions are read by a whitelist, never by sympify/eval.

Issue 11, item 5: ``system.from_dict`` passed declaration strings to ``sympify``, which ran
``os.system`` from a declaration file.
"""

import time

import pytest
import sympy as sp

from motor_twin.config import load_session
from motor_twin.control.general import system
from motor_twin.control.general.derive import derive
from motor_twin.control.general.motors import electrical_motor, rigid_motor
from motor_twin.control.general.system import DeclarationError, from_dict, from_file, parse


def _declaration(rhs: str = "u - B*v - Af*tanh(c*v) + dn", inertia="M", delta=0.0) -> dict:
    return {"name": "probe",
            "channels": [{"state": "x", "rhs": "v", "sensor": "position"},
                         {"state": "v", "rhs": rhs, "inertia": inertia, "sensor": "difference",
                          "delta": delta}],
            "parameters": [{"name": "M", "lo": 1.25, "hi": 4.25, "initial": 2.0},
                           {"name": "B", "lo": 5.0, "hi": 17.5, "initial": 8.0},
                           {"name": "Af", "lo": 2.5, "hi": 10.0, "initial": 4.0},
                           {"name": "dn", "lo": -50.0, "hi": 50.0, "initial": 0.0}],
            "constants": {"c": 1000.0}, "gate_state": 2}


def _yaml_of(data: dict) -> str:
    import json

    return json.dumps(data)          # JSON is YAML


PAYLOADS = [
    ("__import__('os').system('touch {marker}')", "attribute access"),
    ("u + __import__('os').system('touch {marker}')", "attribute access"),
    ("u + __import__('os')", "dunder name __import__"),
    ("u + v.__class__.__mro__[1].__subclasses__()", "attribute access"),
    ("u + eval(\"__import__('os').system('touch {marker}')\")", "call of eval, which is not a declared function"),
    ("u + exec('open(\"{marker}\", \"w\")')", "call of exec"),
    ("u + open('{marker}', 'w').close()", "attribute access"),
    ("u + (lambda: 0)()", "a call of anything but a function name"),
    ("u + (lambda q: q)(1)", "a call of anything but a function name"),
    ("lambda: 0", "lambda is not allowed"),
    ("u + Symbol('q')", "call of Symbol, which is not a declared function"),
    ("u + 'text'", "a string is not allowed"),
    ("u + [q for q in v]", "a comprehension"),
    ("u if v else 0", "a conditional"),
    ("u + (v < 1)", "a comparison"),
    ("import os", "not an expression"),
    ("u; import os", "not an expression"),
    ("u + __builtins__", "dunder name __builtins__"),
    ("u + tanh(v, q=1)", "keyword argument"),
    ("u + sin.__self__", "attribute access"),
    ("u + x[0]", "indexing"),
    ("u + (q := 3)", "assignment"),
    ("u + f'{{v}}'", "f-string"),
    ("u + q", "unknown name q"),
    ("u + tanh", "the function tanh without a call"),
    ("u + 2**10**10**10", "too large"),
    ("u + 1e999", "not finite"),
    ("u + " + "v*" * 6000 + "v", "too long"),
]


@pytest.mark.parametrize("payload, why", PAYLOADS)
def test_a_declaration_file_cannot_run_code(tmp_path, payload, why):
    marker = tmp_path / "pwned"
    f = tmp_path / "evil.yaml"
    f.write_text(_yaml_of(_declaration(rhs=payload.format(marker=marker))))
    t0 = time.perf_counter()
    with pytest.raises(DeclarationError) as err:
        parse(from_file(f))
    assert time.perf_counter() - t0 < 2.0
    message = str(err.value)
    assert message.startswith("probe.channels[1] (v).rhs: ") and why in message, message
    assert "\n" not in message and len(message) < 800
    assert not marker.exists()


@pytest.mark.parametrize("key", ["inertia", "delta"])
def test_every_expression_key_is_read_by_the_whitelist(tmp_path, key):
    marker = tmp_path / "pwned"
    data = _declaration(**{key: f"__import__('os').system('touch {marker}')"})
    with pytest.raises(DeclarationError, match=rf"probe.channels\[1\] \(v\).{key}: .*attribute access"):
        parse(from_dict(data))
    assert not marker.exists()


def test_declared_names_must_be_plain_identifiers():
    for bad in ("__class__", "os.system", "lambda", "a b", ""):
        data = _declaration()
        data["parameters"][0]["name"] = bad
        with pytest.raises(DeclarationError, match=r"probe.parameters.name: .* is not a name"):
            parse(from_dict(data))
    data = _declaration()
    data["constants"] = {"c": "__import__('os')"}
    with pytest.raises(DeclarationError, match=r"probe.constants.c: expected a finite number"):
        from_dict(data)


def test_the_language_reads_what_sympify_read_for_the_documented_forms():
    x, v, u, t, M, B = (sp.Symbol(n, real=True) for n in ("x", "v", "u", "t", "M", "B"))
    names = {s.name: s for s in (x, v, u, t, M, B)}
    read = lambda text: system._sympify(text, names, "k")   # noqa: E731
    assert read("u - B*v + 2.5*x/M - 3") == u - B * v + sp.Float(2.5) * x / M - 3
    assert read("1/2*x") == sp.Rational(1, 2) * x
    assert read("x^2 + v**3 - -x") == x ** 2 + v ** 3 + x          # ^ binds as ** (sympify's reading)
    assert read("2*x^3^2") == 2 * x ** 9
    assert read("sin(2*pi*x/0.06) + exp(-t) + sqrt(M) + atan(v)") == \
        sp.sin(2 * sp.pi * x / sp.Float(0.06)) + sp.exp(-t) + sp.sqrt(M) + sp.atan(v)
    assert read("1e-3*v + E") == sp.Float(1e-3) * v + sp.E


def test_the_shipped_declarations_parse_to_the_expressions_they_declare():
    s = load_session(None)
    x, v, i, u = (sp.Symbol(n, real=True) for n in ("x", "v", "i", "u"))
    M, B, Af, dn, L, R, Ke, c, Kf = (sp.Symbol(n, real=True) for n in ("M", "B", "Af", "dn", "L", "R", "Ke",
                                                                     "c_Sf", "Kf"))
    rigid = parse(rigid_motor(s))
    assert rigid.channels[1].rest == sp.expand(-B * v - Af * sp.tanh(v * c) + dn)
    assert rigid.channels[1].gain == 1 and rigid.channels[1].inertia == M
    elec = parse(electrical_motor(load_session(None, ["motor.model=electrical"])))
    assert elec.channels[1].gain == Kf and elec.channels[2].rest == sp.expand(-R * i - Ke * v)
    assert elec.channels[2].inertia == L


def test_a_declaration_file_gives_the_same_derived_controller_as_the_python_one(tmp_path):
    s = load_session(None)
    python = rigid_motor(s)
    data = {"name": "rigid_motor",
            "channels": [{"state": "x", "rhs": "v", "sensor": "position"},
                         {"state": "v", "rhs": "u - B*v - Af*Sf(v) + dn", "inertia": "M",
                          "sensor": "difference", "delta": 0.0}],
            "parameters": [{"name": p.name, "lo": p.lo, "hi": p.hi, "initial": p.initial, "unit": p.unit}
                           for p in python.parameters],
            "constants": dict(python.constants), "gate_state": 2}
    f = tmp_path / "rigid.yaml"
    f.write_text(_yaml_of(data))
    from_yaml = from_file(f, functions=python.functions)
    a, b = derive(python), derive(from_yaml)
    assert a.alpha == b.alpha and a.z == b.z and a.x_desired == b.x_desired


def test_a_declaration_file_that_is_not_utf8_or_has_a_duplicate_names_the_file(tmp_path):
    f = tmp_path / "decl.yaml"
    f.write_bytes(b"name: probe\n# \xff\n")
    with pytest.raises(DeclarationError, match=rf"^{f}: not UTF-8 text: byte 0xff at byte offset 14 "
                                                r"\(line 2, column 3\)"):
        from_file(f)
    f.write_text("name: probe\nchannels: []\nname: other\n")
    with pytest.raises(DeclarationError, match=rf"^{f}: name: key given twice, at lines 1 and 3"):
        from_file(f)
    f.write_text("name: &n [x, x, x, x, x, x, x, x, x, x]\nchannels: [" + ", ".join(["*n"] * 200) + "]\n")
    with pytest.raises(DeclarationError, match=rf"^{f}: aliases expand to more than"):
        from_file(f)
