"""The house as its imports draw it (docs/design.md): every import of motor_twin/ and drivers/,
at module level or inside a function, is an arrow from one room to another. Arrows point down
the floors or sideways on one floor, never up; no two modules and no two rooms import each
other, however far round; the master and the twin only see frames on a python-can bus.
"""

from __future__ import annotations

import ast
from collections import defaultdict
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
PACKAGES = ("motor_twin", "drivers")

# the floors of docs/design.md, top (5) to bottom (0); a room is a package or a single file
FLOORS = {
    "motor_twin.cli": 5,
    "motor_twin.sweep": 4, "motor_twin.runtime": 4, "motor_twin.health": 4,
    "motor_twin.batch": 3, "motor_twin.control": 3, "motor_twin.telemetry": 3,
    "drivers.cia402": 3, "drivers.twin": 3, "drivers.transport": 3, "drivers.tcp_bus": 3,
    "drivers.direct": 3, "drivers.base": 3, "drivers.bus_capabilities": 3, "drivers.bus_fanout": 3,
    "motor_twin.plant": 2,
    "motor_twin.config": 1,
    "drivers.protocol": 0,
}
# rooms that may import only these others (besides themselves)
ONLY = {
    "motor_twin.plant": set(),                                    # physics, knows nothing else
    "motor_twin.control": {"motor_twin.config", "motor_twin.plant"},   # math: the model's shared leaves
    "drivers.protocol": set(),                                    # CiA 301/402 for both ends
}
# the master and the twin see frames on a python-can bus: neither imports the other, nor a bus
NEVER = {
    "drivers.cia402": {"drivers.twin", "drivers.transport", "drivers.tcp_bus"},
    "drivers.twin": {"drivers.cia402", "drivers.transport", "drivers.tcp_bus"},
}


def _modules() -> dict[str, Path]:
    mods = {}
    for pkg in PACKAGES:
        for path in (ROOT / pkg).rglob("*.py"):
            parts = list(path.relative_to(ROOT).with_suffix("").parts)
            if parts[-1] == "__init__":
                parts.pop()
            mods[".".join(parts)] = path
    return mods


def _imports(name: str, path: Path, known) -> set[str]:
    """The project modules ``name`` imports (the longest known prefix of each name)."""
    out = set()
    is_package = path.name == "__init__.py"
    for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
        if isinstance(node, ast.Import):
            targets = [a.name for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = name.split(".") if is_package else name.split(".")[:-1]
                base = base[:len(base) - (node.level - 1)]
                module = ".".join(base + ([node.module] if node.module else []))
            else:
                module = node.module
            targets = [module] + [f"{module}.{a.name}" for a in node.names]
        else:
            continue
        for target in targets:
            parts = target.split(".")
            while parts and ".".join(parts) not in known:
                parts.pop()
            if parts and ".".join(parts) != name:
                out.add(".".join(parts))
    return out


def _room(module: str) -> str:
    return ".".join(module.split(".")[:2])


def _graph():
    mods = _modules()
    return mods, {name: _imports(name, path, mods) for name, path in mods.items()}


def _cycles(edges: dict[str, set[str]]) -> list[list[str]]:
    """The strongly connected components of more than one node (Tarjan)."""
    index, low, stack, on, found, counter = {}, {}, [], set(), [], [0]

    def visit(v):
        index[v] = low[v] = counter[0]
        counter[0] += 1
        stack.append(v)
        on.add(v)
        for w in edges.get(v, ()):
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            comp = []
            while True:
                w = stack.pop()
                on.discard(w)
                comp.append(w)
                if w == v:
                    break
            if len(comp) > 1:
                found.append(sorted(comp))

    for v in list(edges):
        if v not in index:
            visit(v)
    return found


def test_every_room_is_on_a_floor():
    mods, _ = _graph()
    rooms = {_room(m) for m in mods if m not in PACKAGES}
    assert rooms - set(FLOORS) == set(), "a room docs/design.md does not place"


def test_no_arrow_runs_back_up():
    _, edges = _graph()
    up = sorted(f"{a} -> {b}" for a, targets in edges.items() for b in targets
                if _room(a) in FLOORS and _room(b) in FLOORS and FLOORS[_room(b)] > FLOORS[_room(a)])
    assert up == []


def test_no_import_cycle_between_modules_or_rooms():
    _, edges = _graph()
    assert _cycles(edges) == []
    rooms: dict[str, set[str]] = defaultdict(set)
    for a, targets in edges.items():
        rooms[_room(a)] |= {_room(b) for b in targets if _room(b) != _room(a)}
    assert _cycles(rooms) == []


def test_plant_control_and_protocol_import_only_what_they_stand_on():
    _, edges = _graph()
    bad = sorted(f"{a} -> {b}" for a, targets in edges.items() for b in targets
                 if _room(a) in ONLY and _room(b) != _room(a) and _room(b) not in ONLY[_room(a)])
    assert bad == []


def test_the_master_and_the_twin_import_neither_each_other_nor_a_bus():
    _, edges = _graph()
    bad = sorted(f"{a} -> {b}" for a, targets in edges.items() for b in targets
                 if _room(b) in NEVER.get(_room(a), ()))
    assert bad == []


def _names(node) -> list[str]:
    """The class names an isinstance test names (a tuple of them too)."""
    items = node.elts if isinstance(node, ast.Tuple) else [node]
    return [n.attr if isinstance(n, ast.Attribute) else getattr(n, "id", "") for n in items]


def test_no_module_in_drivers_asks_a_bus_what_class_it_is():
    """A bus says what it can do (drivers/bus_capabilities.py); nothing in drivers/ tests its
    class or probes it for an attribute."""
    found = []
    for path in (ROOT / "drivers").rglob("*.py"):
        for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
            if not (isinstance(node, ast.Call) and isinstance(node.func, ast.Name) and len(node.args) >= 2):
                continue
            where = f"{path.relative_to(ROOT)}:{node.lineno}"
            if node.func.id == "isinstance" and any(n.endswith(("Bus", "BusABC")) for n in _names(node.args[1])):
                found.append(f"{where} isinstance(..., {ast.unparse(node.args[1])})")
            if node.func.id in ("getattr", "hasattr") and ast.unparse(node.args[0]).split(".")[-1] == "bus" \
                    and path.name != "bus_capabilities.py":
                found.append(f"{where} {ast.unparse(node)}")
    assert found == []
