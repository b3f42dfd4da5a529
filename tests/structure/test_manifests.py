"""Package boundaries: every package.xml declares exactly the ROS packages its Python code uses
(imports, and the packages whose executables or share data it names), the workspace's package
graph has no cycle, and only the bring-up tools use the simulator."""
from __future__ import annotations

import ast
import xml.etree.ElementTree as ET

import pytest

from conftest import REPO_ROOT

SRC = REPO_ROOT / 'src'
PACKAGES = sorted(p.parent.name for p in SRC.glob('*/package.xml'))
RUN_DEPENDS = ('depend', 'exec_depend')
#: Calls whose first argument names a package used at run time (its executables or share data).
RUNTIME_CALLS = {'ros', 'executable_path', 'params_file', 'share_path', 'get_package_prefix',
                 'get_package_share_directory'}


def _manifest(pkg: str) -> set[str]:
    root = ET.parse(SRC / pkg / 'package.xml').getroot()
    assert root.findtext('name') == pkg
    return {e.text.strip() for tag in RUN_DEPENDS for e in root.iter(tag)}


def _call_name(node: ast.Call) -> str:
    f = node.func
    return f.attr if isinstance(f, ast.Attribute) else getattr(f, 'id', '')


def _uses(pkg: str) -> dict[str, set[str]]:
    """Top-level module or package -> files of ``pkg``'s Python package that use it: absolute
    imports (lazy ones inside functions included) and ``ProcessSpec.ros('<package>', ...)``,
    ``params_file('<package>', ...)``, ``share_path('<package>', ...)`` and the like."""
    out: dict[str, set[str]] = {}
    for f in sorted((SRC / pkg / pkg).rglob('*.py')):
        for node in ast.walk(ast.parse(f.read_text(), str(f))):
            if isinstance(node, ast.Import):
                names = [a.name for a in node.names]
            elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
                names = [node.module]
            elif (isinstance(node, ast.Call) and _call_name(node) in RUNTIME_CALLS and node.args
                  and isinstance(getattr(node.args[0], 'value', None), str)):
                names = [node.args[0].value]
            else:
                continue
            for n in names:
                out.setdefault(n.split('.')[0], set()).add(str(f.relative_to(SRC)))
    return out


@pytest.fixture(scope='module')
def ros_packages() -> set[str]:
    """Every package of the ament index (the ROS packages; pip modules such as numpy are not)."""
    packages = pytest.importorskip('ament_index_python.packages')
    names = set(packages.get_packages_with_prefixes())
    if not set(PACKAGES) <= names:
        pytest.skip('the workspace is not built and sourced (bash scripts/build.sh)')
    return names


def test_the_workspace_has_the_eight_packages():
    assert PACKAGES == ['admm_node', 'roller_node', 'truss_bringup', 'truss_kinematics',
                        'truss_msgs', 'truss_planner', 'truss_sim', 'truss_util']


@pytest.mark.parametrize('pkg', [p for p in PACKAGES if (SRC / p / p).is_dir()])
def test_manifest_declares_exactly_the_used_ros_packages(pkg, ros_packages):
    imported = {m: files for m, files in _uses(pkg).items() if m in ros_packages and m != pkg}
    declared = _manifest(pkg) & ros_packages
    missing = sorted(set(imported) - declared)
    unused = sorted(declared - set(imported))
    assert not missing, f'{pkg}/package.xml lacks ' + '; '.join(
        f'{m} (used in {", ".join(sorted(imported[m]))})' for m in missing)
    assert not unused, f'{pkg}/package.xml declares {unused}, which its code never uses'


def test_package_graph_has_no_cycle():
    graph = {p: _manifest(p) & set(PACKAGES) for p in PACKAGES}
    state: dict[str, int] = {}          # 1: on the DFS stack, 2: done

    def visit(p: str, path: list[str]) -> None:
        state[p] = 1
        for q in sorted(graph[p]):
            if state.get(q) == 1:
                pytest.fail('dependency cycle: ' + ' -> '.join(path[path.index(q):] + [q]))
            if q not in state:
                visit(q, path + [q])
        state[p] = 2

    for p in PACKAGES:
        if p not in state:
            visit(p, [p])


def test_only_the_bringup_tools_use_the_simulator():
    users = sorted(p for p in PACKAGES if (SRC / p / p).is_dir() and p != 'truss_sim'
                   and 'truss_sim' in _uses(p))
    assert users == ['truss_bringup']


@pytest.mark.parametrize('pkg', ['admm_node', 'roller_node', 'truss_planner'])
def test_module_packages_stand_on_truss_util_alone(pkg):
    """A module on a real robot needs the shared plumbing, not the simulator or the tools."""
    deps = _manifest(pkg) & set(PACKAGES)
    assert 'truss_util' in deps and not deps & {'truss_sim', 'truss_bringup'}


@pytest.mark.parametrize('pkg', [p for p in PACKAGES if (SRC / p / 'setup.py').is_file()])
def test_every_console_script_names_a_function_of_the_package(pkg):
    tree = ast.parse((SRC / pkg / 'setup.py').read_text())
    scripts = [n.value for n in ast.walk(tree)
               if isinstance(n, ast.Constant) and isinstance(n.value, str) and ' = ' in n.value
               and ':' in n.value]
    for entry in scripts:
        name, target = (s.strip() for s in entry.split('='))
        module, func = target.split(':')
        assert module.split('.')[0] == pkg, entry
        path = SRC / pkg / (module.replace('.', '/') + '.py')
        assert path.is_file(), f'{pkg}: console script {name}: no module {module}'
        defs = {n.name for n in ast.parse(path.read_text()).body if isinstance(n, ast.FunctionDef)}
        assert func in defs, f'{pkg}: console script {name}: {module} has no {func}()'
