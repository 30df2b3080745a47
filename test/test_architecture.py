"""Import graph of swg_actuator: no cycles, no upward imports, no private names across modules.

Every module of the package is parsed with :mod:`ast` (nothing is imported), and every
``import``/``from ... import`` statement anywhere in it -- module level, inside a function
or a method, under ``if TYPE_CHECKING`` -- is an edge.  A lazy (function-level) import
counts like any other: it hides a dependency from a reader but not from Python, and a
cycle through one still means the two modules cannot be understood (or tested) alone.

Layers, lowest first (docs/architecture.md explains each)::

    0 foundation  swg_actuator (package), schema, jit_cache
    1 control     control/      control laws, servo drive, setpoint waveforms
    2 model       model/        gear physics, kernels, simulators
    3 robot       robot/        joints of a robot, URDF in, batch runs
    4 loop        loop/         real-time loop logic (pacing, supervision)
    5 scenario    scenario.py   batch closed/open-loop runs (also reference.py, and
                  jit_warm.py, which calls the kernels of layers 1-3 as the nodes do)
    6 analysis    analysis/     figures from records (phase lag, steps, ...)
    7 bag         bag/          rosbag2-layout MCAP write/read, loop records
    8 study       study/        the article's study, sweeps, plots
    9 nodes       nodes/        rclpy nodes (the only layer that imports ROS)
    10 cli        cli/          command-line tools

A module may import modules of its own layer and of lower layers, never of a higher
one; a ``cli`` module imports no other ``cli`` module (shared code goes into a core layer).
"""

import ast
from pathlib import Path

PACKAGE = 'swg_actuator'
ROOT = Path(__file__).resolve().parents[1] / PACKAGE

#: Layer rank of each top-level part of the package (see the module docstring).
LAYERS = {
    PACKAGE: 0, 'schema': 0, 'jit_cache': 0, 'stamps': 0,
    'control': 1,
    'model': 2,
    'robot': 3,
    'loop': 4,
    'scenario': 5, 'reference': 5, 'jit_warm': 5,
    'analysis': 6,
    'bag': 7,
    'study': 8,
    'nodes': 9,
    'cli': 10,
}
#: Layers whose modules may not import each other.
NO_PEER_IMPORTS = {'cli'}

#: The known exceptions, each an exact (importer, imported[, name]) edge.  Nothing else
#: may break a rule, and an entry that no longer occurs fails the test (so it is removed
#: with the fix).
KNOWN_UPWARD = set()
KNOWN_PRIVATE = set()


def module_name(path):
    """Dotted module name of a file under ROOT (packages by their ``__init__``)."""
    parts = path.relative_to(ROOT.parent).with_suffix('').parts
    if parts[-1] == '__init__':
        parts = parts[:-1]
    return '.'.join(parts)


def all_modules():
    """``{dotted name: path}`` of every module of the package."""
    return {module_name(p): p for p in sorted(ROOT.rglob('*.py'))}


def imports_of(name, path, modules):
    """Edges out of one module: a list of ``(imported module, imported name or None, line)``.

    ``from a.b import c`` is an edge to ``a.b.c`` when that is a module, else to ``a.b``
    naming ``c``; relative imports are resolved against the module's package.
    """
    return [e[:3] for e in _import_records(name, path, modules)]


def _import_records(name, path, modules):
    """Like :func:`imports_of`, plus the local name a module is bound to (or None)."""
    package = name if path.name == '__init__.py' else name.rpartition('.')[0]
    out = []
    for node in ast.walk(ast.parse(path.read_text(), str(path))):
        if isinstance(node, ast.Import):
            out += [(a.name, None, node.lineno, a.asname) for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                parts = package.split('.')
                base = parts[:len(parts) - node.level + 1]
                target = '.'.join(base + ([node.module] if node.module else []))
            else:
                target = node.module
            for a in node.names:
                sub = f'{target}.{a.name}'
                out.append((sub, None, node.lineno, a.asname or a.name) if sub in modules
                           else (target, a.name, node.lineno, None))
    return [e for e in out if e[0] == PACKAGE or e[0].startswith(PACKAGE + '.')]


def module_aliases(name, path, modules):
    """Local names bound to package modules (``import a.b as x``, ``from a import b``)."""
    return {bound: mod for mod, _, _, bound in _import_records(name, path, modules)
            if bound and mod in modules}


def graph():
    """Return ``{module: [(imported module, name, line)]}`` and the modules, whole package."""
    modules = all_modules()
    return {n: imports_of(n, p, modules) for n, p in modules.items()}, modules


def layer_of(module):
    """(layer name, rank) of a dotted module name."""
    parts = module.split('.')
    key = parts[1] if len(parts) > 1 else PACKAGE
    assert key in LAYERS, f'{module}: no layer assigned; add {key!r} to LAYERS'
    return key, LAYERS[key]


def cycles(edges):
    """Strongly connected components with more than one module (Tarjan), or self-imports."""
    index, low, stack, on, out = {}, {}, [], set(), []
    counter = [0]

    def visit(v):
        index[v] = low[v] = counter[0]
        counter[0] += 1
        stack.append(v)
        on.add(v)
        for w in sorted(edges.get(v, ())):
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
            if len(comp) > 1 or v in edges.get(v, ()):
                out.append(sorted(comp))

    for v in sorted(edges):
        if v not in index:
            visit(v)
    return out


def module_edges(g):
    """Return ``{module: set of imported modules}``."""
    return {m: {t for t, _, _ in es if t != m} for m, es in g.items()}


def test_every_part_of_the_package_has_a_layer():
    g, modules = graph()
    for m in modules:
        layer_of(m)


def test_no_import_cycles_lazy_imports_included():
    g, _ = graph()
    found = cycles(module_edges(g))
    assert found == [], 'import cycles (function-level imports count): ' + '; '.join(
        ' <-> '.join(c) for c in found)


def test_cycle_finder_finds_a_cycle_through_three_modules():
    assert cycles({'a': {'b'}, 'b': {'c'}, 'c': {'a'}, 'd': {'a'}}) == [['a', 'b', 'c']]
    assert cycles({'a': {'b'}, 'b': set()}) == []


def upward_imports(g):
    """Edges that go to a higher layer or between two cli modules: ``{(src, dst): line}``."""
    bad = {}
    for src, es in g.items():
        ls, rs = layer_of(src)
        for dst, _, line in es:
            ld, rd = layer_of(dst)
            if rd > rs or (ls == ld and ls in NO_PEER_IMPORTS and src != dst):
                bad.setdefault((src, dst), line)
    return bad


def test_no_upward_imports_and_no_cli_to_cli_imports():
    g, _ = graph()
    bad = upward_imports(g)
    unexpected = {e: line for e, line in bad.items() if e not in KNOWN_UPWARD}
    assert unexpected == {}, 'upward imports: ' + '; '.join(
        f'{s} (line {line}) -> {d}' for (s, d), line in sorted(unexpected.items()))
    gone = KNOWN_UPWARD - set(bad)
    assert not gone, f'fixed, remove from KNOWN_UPWARD: {sorted(gone)}'


def test_core_layers_never_import_nodes_or_cli():
    g, _ = graph()
    for src, es in g.items():
        if layer_of(src)[0] in ('nodes', 'cli'):
            continue
        for dst, _, line in es:
            assert layer_of(dst)[0] not in ('nodes', 'cli'), f'{src} line {line} -> {dst}'


def private_uses(g, modules):
    """Return ``{(module, other module, private name): line}`` (``from x import _y``, ``x._y``)."""
    found = {}
    for src, es in g.items():
        for dst, name, line in es:
            if name and name.startswith('_') and not name.startswith('__') and dst != src:
                found.setdefault((src, dst, name), line)
        aliases = module_aliases(src, modules[src], modules)
        for node in ast.walk(ast.parse(modules[src].read_text())):
            if (isinstance(node, ast.Attribute) and isinstance(node.value, ast.Name)
                    and node.value.id in aliases and node.attr.startswith('_')
                    and not node.attr.startswith('__') and aliases[node.value.id] != src):
                found.setdefault((src, aliases[node.value.id], node.attr), node.lineno)
    return found


def test_no_module_uses_another_modules_private_name():
    g, modules = graph()
    found = private_uses(g, modules)
    unexpected = {k: v for k, v in found.items() if k not in KNOWN_PRIVATE}
    assert unexpected == {}, 'private names used across modules: ' + '; '.join(
        f'{s} line {line}: {d}.{n}' for (s, d, n), line in sorted(unexpected.items()))
    gone = KNOWN_PRIVATE - set(found)
    assert not gone, f'fixed, remove from KNOWN_PRIVATE: {sorted(gone)}'


def test_the_checks_see_lazy_relative_and_attribute_imports(tmp_path):
    # A synthetic package: a lazy relative import upward, a private attribute through an
    # aliased module, a cli -> cli import.  Each check must report it.
    pkg = tmp_path / PACKAGE
    for d in ('model', 'cli', 'analysis'):
        (pkg / d).mkdir(parents=True)
        (pkg / d / '__init__.py').write_text('')
    (pkg / '__init__.py').write_text('')
    (pkg / 'model' / 'a.py').write_text('def f():\n    from ..cli import b\n    return b\n')
    (pkg / 'cli' / 'b.py').write_text('from . import c\n')
    (pkg / 'cli' / 'c.py').write_text('import swg_actuator.analysis.d as d\nx = d._hidden\n')
    (pkg / 'analysis' / 'd.py').write_text('_hidden = 1\n')
    modules = {module_name_in(p, tmp_path): p for p in sorted(pkg.rglob('*.py'))}
    g = {n: imports_of(n, p, modules) for n, p in modules.items()}
    up = upward_imports(g)
    assert ('swg_actuator.model.a', 'swg_actuator.cli.b') in up
    assert ('swg_actuator.cli.b', 'swg_actuator.cli.c') in up
    assert ('swg_actuator.cli.c', 'swg_actuator.analysis.d', '_hidden') in private_uses(
        g, modules)


def module_name_in(path, root):
    """Dotted name of a file relative to ``root`` (for the synthetic package)."""
    parts = path.relative_to(root).with_suffix('').parts
    return '.'.join(parts[:-1] if parts[-1] == '__init__' else parts)
