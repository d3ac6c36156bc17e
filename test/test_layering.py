"""The packages are layered bottom-up (docs/architecture.md, "Layers"), checked on the source.

Every module's imports are read with `ast` (at module level and inside functions alike) and
each project module gets a layer:

    0 core        obb_fabric: state, geometry, cell geometry, the transport trajectory,
                  clearance, file locations, parameter specs; no rclpy
    1 ROS         the rest of obb_fabric: clouds, bags, QoS, node start-up, TF, input guards,
                  the generic nodes (bag player and recorder, endpoint adapter)
    2 driver      obb_fabric_driver
    3 perception  obb_fabric_perception
    4 sim         obb_fabric_sim (the twin; uses the driver's fake RC8 and perception's camera)
    5 predictor   obb_fabric_predictor (the physics baseline runs the twin)
    6 planner     obb_fabric_planner (plans with a predictor)
    7 app         obb_fabric_app, and each package's `cli.py` and `bench.py` (its verbs of the
                  `obb-fabric` CLI)

A module may import its own layer and those below it, never one above; no module imports
another that, through any chain, imports it back.

Imports go at the top of a module. A function imports only what is slow to import or needs a
ROS environment, deferred until it runs (`obb-fabric --help`, a test, a node that does not
need it): torch, Open3D, Matplotlib, rclpy and launch, ROS message packages, the ament index
(an installed package's share folder), SciPy's stats and integrate, the optional tf2_ros,
and every project module that imports one of them at
its top (its top-level imports, followed through the project).
"""

import ast
import pathlib
import sys

import pytest

ROOT = pathlib.Path(__file__).resolve().parents[1]
LAYERS = ['core', 'ROS', 'obb_fabric_driver', 'obb_fabric_perception', 'obb_fabric_sim',
          'obb_fabric_predictor', 'obb_fabric_planner', 'app']
#: The modules of obb_fabric that form the core (no rclpy, nothing of the ROS layer).
CORE = {'obb_fabric', 'obb_fabric.obb', 'obb_fabric.geometry', 'obb_fabric.cell_geometry',
        'obb_fabric.trajectory', 'obb_fabric.clearance', 'obb_fabric.paths',
        'obb_fabric.parameters', 'obb_fabric.topics', 'obb_fabric.processes'}
#: Module names that belong to the application layer in whichever package they are.
APP_MODULES = {'cli', 'bench'}


def project_modules() -> dict:
    """Return {dotted module name: path} of every module of the project's Python packages."""
    modules = {}
    for package in sorted(ROOT.glob('obb_fabric*/__init__.py')):
        name = package.parent.name
        for path in sorted(package.parent.glob('*.py')):
            modules[name if path.stem == '__init__' else f'{name}.{path.stem}'] = path
    return modules


def layer(module: str) -> int:
    """Return the layer index of a project module."""
    package, _, name = module.partition('.')
    if package == 'obb_fabric':
        return LAYERS.index('core' if module in CORE else 'ROS')
    if package == 'obb_fabric_app' or name in APP_MODULES:
        return LAYERS.index('app')
    return LAYERS.index(package)


def imports(path: pathlib.Path):
    """Yield (imported dotted name, line) for every absolute import in the file."""
    for node in ast.walk(ast.parse(path.read_text(), str(path))):
        if isinstance(node, ast.Import):
            for alias in node.names:
                yield alias.name, node.lineno
        elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
            yield node.module, node.lineno
            for alias in node.names:     # `from package import module`
                yield f'{node.module}.{alias.name}', node.lineno


def project_imports(modules: dict) -> dict:
    """Return {module: {(imported project module, line)}}; a module's own package excluded."""
    graph = {}
    for module, path in modules.items():
        graph[module] = {(name, line) for name, line in imports(path)
                         if name in modules and name != module and name != module.split('.')[0]}
    return graph


MODULES = project_modules()
GRAPH = project_imports(MODULES)

#: What a function may import (module docstring); ROS message packages too (is_heavy).
HEAVY = {'torch', 'open3d', 'matplotlib', 'rclpy', 'launch', 'launch_ros', 'tf2_ros',
         'ament_index_python', 'scipy.stats', 'scipy.integrate'}


def _top_level_imports(path: pathlib.Path):
    """Yield the names a module imports when it is imported (module body, if and try)."""
    statements = list(ast.parse(path.read_text(), str(path)).body)
    while statements:
        node = statements.pop()
        if isinstance(node, (ast.If, ast.Try)):
            statements += node.body + node.orelse + getattr(node, 'finalbody', [])
            statements += [s for h in getattr(node, 'handlers', []) for s in h.body]
        elif isinstance(node, ast.Import):
            yield from (alias.name for alias in node.names)
        elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
            yield node.module
            yield from (f'{node.module}.{alias.name}' for alias in node.names)


def is_heavy(name: str, _seen=None) -> bool:
    """Whether importing `name` costs what a function may defer (HEAVY, the module docstring)."""
    root = name.split('.')[0]
    if any(name == h or name.startswith(h + '.') for h in HEAVY) or \
            root.endswith(('_msgs', '_interfaces')):
        return True
    if name not in MODULES:
        return False
    seen = _seen if _seen is not None else set()
    seen.add(name)
    return any(is_heavy(n, seen) for n in _top_level_imports(MODULES[name])
               if n not in seen and n != name.split('.')[0])


def function_imports(path: pathlib.Path):
    """Yield (imported name, line) of every import inside a function of the file."""
    for function in ast.walk(ast.parse(path.read_text(), str(path))):
        if isinstance(function, (ast.FunctionDef, ast.AsyncFunctionDef)):
            for node in ast.walk(function):
                if isinstance(node, ast.Import):
                    yield from ((alias.name, node.lineno) for alias in node.names)
                elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
                    yield node.module, node.lineno


def test_every_package_has_a_layer():
    packages = {m.split('.')[0] for m in MODULES}
    unplaced = {p for p in packages
                if p not in LAYERS and p not in ('obb_fabric', 'obb_fabric_app')}
    assert not unplaced, f'place these packages in LAYERS: {sorted(unplaced)}'


def test_no_module_imports_a_higher_layer():
    upward = [f'{MODULES[m].relative_to(ROOT)}:{line}: {m} ({LAYERS[layer(m)]}) imports '
              f'{name} ({LAYERS[layer(name)]})'
              for m, edges in GRAPH.items() for name, line in sorted(edges)
              if layer(name) > layer(m)]
    assert not upward, '\n'.join(upward)


def test_the_core_imports_no_rclpy():
    found = [f'{MODULES[m].relative_to(ROOT)}:{line}: {name}'
             for m in sorted(CORE & set(MODULES)) for name, line in imports(MODULES[m])
             if name.split('.')[0] in ('rclpy', 'launch', 'launch_ros')]
    assert not found, '\n'.join(found)


def test_no_import_cycle():
    sys.setrecursionlimit(max(sys.getrecursionlimit(), 10 * len(MODULES)))
    edges = {m: sorted({name for name, _ in e}) for m, e in GRAPH.items()}
    state, cycles = {}, []

    def visit(module, path):
        state[module] = 'open'
        for name in edges[module]:
            if state.get(name) == 'open':
                cycles.append(' -> '.join(path[path.index(name):] + [name]))
            elif name not in state:
                visit(name, path + [name])
        state[module] = 'done'

    for module in sorted(edges):
        if module not in state:
            visit(module, [module])
    assert not cycles, '\n'.join(cycles)


def test_a_function_imports_only_what_is_slow_to_import():
    found = sorted({f'{MODULES[m].relative_to(ROOT)}:{line}: {name}'
                    for m in MODULES for name, line in function_imports(MODULES[m])
                    if not is_heavy(name)
                    and not any(is_heavy(f'{name}.{a}') for a in _names_at(MODULES[m], line))})
    assert not found, 'import these at the top of the module:\n' + '\n'.join(found)


def _names_at(path: pathlib.Path, line: int):
    """Return the names a `from X import a, b` at `line` imports (for `from pkg import mod`)."""
    for node in ast.walk(ast.parse(path.read_text(), str(path))):
        if isinstance(node, ast.ImportFrom) and node.lineno == line:
            return [alias.name for alias in node.names]
    return []


@pytest.mark.parametrize('source, expected', [
    ('import obb_fabric_planner.search\nfrom obb_fabric_sim import cell\n',
     {'obb_fabric_planner.search', 'obb_fabric_sim', 'obb_fabric_sim.cell'}),
    ('def f():\n    from obb_fabric_predictor.registry import load_predictor\n',
     {'obb_fabric_predictor.registry', 'obb_fabric_predictor.registry.load_predictor'}),
])
def test_the_parser_sees_top_level_and_function_local_imports(tmp_path, source, expected):
    path = tmp_path / 'm.py'
    path.write_text(source)
    assert {name for name, _ in imports(path)} == expected
