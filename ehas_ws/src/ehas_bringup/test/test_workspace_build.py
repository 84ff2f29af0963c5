"""The workspace builds with colcon into the layout `ros2 run` needs; package.xml files are true.

The build tests copy ``ehas_ws/src`` into a temporary workspace (``build/``, ``install/`` and
``log/`` must never appear in the checkout), run ``python -m colcon build`` there, once as a copy
install and once with ``--symlink-install``, and check for every package what ``ros2 run`` and
``ros2 launch`` look up: the ament index marker, ``share/<pkg>/package.xml``, the configs under
``share/<pkg>/config/`` and one executable per console entry point in ``lib/<pkg>/``. Then
installed executables run from the sourced install (``. install/setup.sh``).

The dependency tests read every package's Python sources with ``ast`` at run time, so imports
that other work adds later are checked too: each imported module must be declared in that
package's package.xml, and the packages depend one way only (docs/architecture.md).
"""
import ast
import importlib.util
import os
import shutil
import stat
import subprocess
import sys
import warnings
import xml.etree.ElementTree as ElementTree
from pathlib import Path

import pytest

SOURCE_SPACE = Path(__file__).resolve().parents[2]
PACKAGES = tuple(sorted(path.parent.name for path in SOURCE_SPACE.glob('*/package.xml')))
BUILD_MODES = ('copy', 'symlink')
BUILD_TIMEOUT = 300.0  # s; a build takes 3-4 s on an idle machine, 12-17 s on 2 busy cores
RUN_TIMEOUT = 120.0  # s; draw_surface compiles its numba kernels on the first run

# Python module -> rosdep key. ROS packages are their own key; third-party modules use the
# rosdistro keys (rosdep/python.yaml), the MCAP ones the `-pip` form for pip-only packages.
ROS_PACKAGES = frozenset((
    'rclpy', 'std_msgs', 'sensor_msgs', 'geometry_msgs', 'rosgraph_msgs', 'std_srvs',
    'rcl_interfaces', 'builtin_interfaces', 'diagnostic_msgs', 'ament_index_python', 'launch',
    'launch_ros', 'rosidl_parser'))
THIRD_PARTY_KEYS = {
    'numpy': 'python3-numpy',
    'scipy': 'python3-scipy',
    'yaml': 'python3-yaml',
    'numba': 'python3-numba',
    'matplotlib': 'python3-matplotlib',
    'mcap': 'python3-mcap-pip',
    'mcap_ros2': 'python3-mcap-ros2-support-pip',
    'zstandard': 'python3-zstandard',
    'rosbags': 'python3-rosbags-pip',
    'distributed': 'python3-distributed',
    'cma': 'python3-cma-pip',
    'pytest': 'python3-pytest',
}
# Bloom adds python3-setuptools to every ament_python package, so setup.py's import of it is
# covered by the build type and needs no tag of its own.
BUILD_TYPE_MODULES = {'ament_python': frozenset(('setuptools',))}
RUNTIME_TAGS = ('exec_depend', 'depend')
TEST_TAGS = ('test_depend', 'exec_depend', 'depend')
# docs/architecture.md's import table: the plant, the controller, the load profile and the log
# tools -> ehas_graph only, never each other; the tuner -> those five; bringup -> all.
_NODE_CORES = ('ehas_graph', 'ehas_plant', 'ehas_fuzzy_controller', 'ehas_load_profile')
ALLOWED_WORKSPACE_IMPORTS = {
    'ehas_graph': frozenset(),
    'ehas_plant': frozenset(('ehas_graph',)),
    'ehas_fuzzy_controller': frozenset(('ehas_graph',)),
    'ehas_load_profile': frozenset(('ehas_graph',)),
    'ehas_log': frozenset(('ehas_graph',)),
    'ehas_pso_tuner': frozenset((*_NODE_CORES, 'ehas_log')),
    'ehas_bringup': frozenset((*_NODE_CORES, 'ehas_log', 'ehas_pso_tuner')),
}
# Tests may also use what their package does not: the controller's realtime-loop test closes
# the loop over the reference driver's emulated cylinder (ehas_plant.driver_support), a
# test_depend that makes no cycle because the plant never imports the controller.
ALLOWED_TEST_IMPORTS = {'ehas_fuzzy_controller': frozenset(('ehas_plant',))}

requires_colcon = pytest.mark.skipif(
    importlib.util.find_spec('colcon_core') is None,
    reason='colcon is not importable in this interpreter; scripts/setup.sh installs colcon-core '
           'and colcon-ros from requirements.txt')


def read_manifest(package):
    """Parse ``<package>/package.xml`` into its format, name, build type and dependencies."""
    root = ElementTree.parse(SOURCE_SPACE / package / 'package.xml').getroot()
    depends = {}
    for element in root:
        if element.tag.endswith('depend'):
            depends.setdefault(element.tag, set()).add(element.text.strip())
    return {
        'format': root.get('format'),
        'name': root.findtext('name', '').strip(),
        'build_type': root.findtext('export/build_type', '').strip(),
        'depends': depends,
    }


def declared(manifest, tags):
    """Union of the dependency keys a manifest declares under ``tags``."""
    return set().union(*(manifest['depends'].get(tag, set()) for tag in tags))


def console_scripts(package):
    """``{executable: 'module:function'}`` from the ``entry_points`` literal in setup.py."""
    tree = ast.parse((SOURCE_SPACE / package / 'setup.py').read_text(encoding='utf-8'))
    for node in ast.walk(tree):
        if isinstance(node, ast.keyword) and node.arg == 'entry_points':
            scripts = ast.literal_eval(node.value).get('console_scripts', [])
            return dict((part.strip() for part in line.split('=', 1)) for line in scripts)
    raise AssertionError(f'{package}/setup.py has no entry_points keyword')


def python_sources(package):
    """Every ``.py`` file of a package, with its role: ``'runtime'``, ``'test'`` or ``'build'``."""
    root = SOURCE_SPACE / package
    for path in sorted(root.rglob('*.py')):
        relative = path.relative_to(root)
        if '__pycache__' in relative.parts:
            continue
        if relative == Path('setup.py'):
            role = 'build'
        elif relative.parts[0] == 'test':
            role = 'test'
        else:
            role = 'runtime'
        yield path, role


def imported_modules(path):
    """Top-level names of the absolute imports in a file (function-level imports included)."""
    tree = ast.parse(path.read_text(encoding='utf-8'), str(path))
    names = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            names.update(alias.name.split('.')[0] for alias in node.names)
        elif isinstance(node, ast.ImportFrom) and node.level == 0:
            names.add(node.module.split('.')[0])
    return {name for name in names if name not in sys.stdlib_module_names}


def rosdep_key(module):
    """The package.xml key that provides ``module``, or None when it has no mapping here."""
    if module in ROS_PACKAGES or module in PACKAGES:
        return module
    return THIRD_PARTY_KEYS.get(module)


def test_manifests_are_format_3_ament_python_packages():
    assert set(PACKAGES) == set(ALLOWED_WORKSPACE_IMPORTS)
    for package in PACKAGES:
        manifest = read_manifest(package)
        assert manifest['format'] == '3', package
        assert manifest['name'] == package
        assert manifest['build_type'] == 'ament_python', package
        assert (SOURCE_SPACE / package / 'resource' / package).is_file(), package


def test_every_import_is_declared_in_package_xml():
    missing, unmapped, unused = [], [], []
    for package in PACKAGES:
        manifest = read_manifest(package)
        runtime_keys = declared(manifest, RUNTIME_TAGS)
        test_keys = declared(manifest, TEST_TAGS)
        implied = BUILD_TYPE_MODULES.get(manifest['build_type'], frozenset())
        used_at_runtime = set()
        for path, role in python_sources(package):
            where = path.relative_to(SOURCE_SPACE)
            for module in sorted(imported_modules(path) - {package}):
                if (path.parent / f'{module}.py').is_file():
                    continue    # a module beside the file (a test's oracle), no dependency
                if role == 'build':
                    if module not in implied:
                        missing.append(f'{where}: build-time import {module!r} is not covered '
                                       f'by build type {manifest["build_type"]!r}')
                    continue
                key = rosdep_key(module)
                if key is None:
                    unmapped.append(f'{where}: {module!r}')
                    continue
                if role == 'runtime':
                    used_at_runtime.add(key)
                allowed_tags = RUNTIME_TAGS if role == 'runtime' else TEST_TAGS
                if key not in (runtime_keys if role == 'runtime' else test_keys):
                    missing.append(f'{where}: imports {module!r}; declare '
                                   f'<{allowed_tags[0]}>{key}</{allowed_tags[0]}> in '
                                   f'{package}/package.xml')
        unused.extend(f'{package}: {key}' for key in sorted(runtime_keys - used_at_runtime))
    assert not unmapped, ('imported modules without a rosdep key in this test (add them to '
                          'THIRD_PARTY_KEYS and to package.xml): ' + ', '.join(unmapped))
    assert not missing, 'undeclared dependencies:\n' + '\n'.join(missing)
    if unused:
        # Declared but not imported by the package's own code: allowed (a node may need a message
        # package only through another one), reported so the list can be kept short.
        warnings.warn('package.xml runtime dependencies that no source file imports: '
                      + ', '.join(unused))


def test_workspace_packages_depend_one_way():
    violations = []
    for package in PACKAGES:
        others = set(PACKAGES) - {package}
        for path, role in python_sources(package):
            allowed = ALLOWED_WORKSPACE_IMPORTS[package]
            if role == 'test':
                allowed = allowed | ALLOWED_TEST_IMPORTS.get(package, frozenset())
            for module in sorted(imported_modules(path) & others):
                if module not in allowed:
                    violations.append(f'{path.relative_to(SOURCE_SPACE)} imports {module}')
    assert not violations, ("imports against docs/architecture.md's table (the nodes and the log "
                            'tools -> ehas_graph only, the tuner -> those five, bringup -> '
                            'all):\n' + '\n'.join(violations))


def test_console_entry_points_name_existing_main_functions():
    for package in PACKAGES:
        for executable, target in console_scripts(package).items():
            module, _, function = target.partition(':')
            path = SOURCE_SPACE / package / Path(*module.split('.'))
            path = path / '__init__.py' if path.is_dir() else path.with_suffix('.py')
            assert path.is_file(), f'{package} {executable}: module {module} has no source file'
            tree = ast.parse(path.read_text(encoding='utf-8'))
            functions = {node.name for node in tree.body if isinstance(node, ast.FunctionDef)}
            assert function in functions, f'{package} {executable}: {module} has no {function}()'


def copy_source_space(workspace):
    """Copy ``ehas_ws/src`` to ``workspace/src`` without caches and setuptools metadata."""
    shutil.copytree(SOURCE_SPACE, workspace / 'src',
                    ignore=shutil.ignore_patterns('__pycache__', '*.egg-info'))


def sourced_environment(install):
    """The environment after ``. install/setup.sh``, as a user gets it before ``ros2 run``."""
    result = subprocess.run(['sh', '-c', '. "$0/setup.sh" && env -0', str(install)],
                            capture_output=True, check=True, timeout=RUN_TIMEOUT)
    pairs = (entry.split('=', 1) for entry in result.stdout.decode().split('\0') if '=' in entry)
    return dict(pairs)


@pytest.fixture(scope='module')
def colcon_build(tmp_path_factory):
    """``build(mode) -> (workspace, install, sourced environment)``; one build per mode."""
    builds = {}

    def build(mode):
        if mode not in builds:
            workspace = tmp_path_factory.mktemp(f'colcon_{mode}')
            copy_source_space(workspace)
            env = dict(os.environ, COLCON_HOME=str(workspace / 'colcon_home'))
            command = [sys.executable, '-m', 'colcon', '--log-base', str(workspace / 'log'),
                       'build', '--base-paths', str(workspace / 'src'),
                       '--build-base', str(workspace / 'build'),
                       '--install-base', str(workspace / 'install')]
            if mode == 'symlink':
                command.append('--symlink-install')
            result = subprocess.run(command, cwd=workspace, env=env, capture_output=True,
                                    text=True, timeout=BUILD_TIMEOUT)
            assert result.returncode == 0, (f'{" ".join(command)} failed:\n'
                                            f'{result.stdout[-4000:]}\n{result.stderr[-4000:]}')
            # colcon-ros warns and then installs the ament index marker or package.xml itself
            # when setup.py does not; pip installs and other build tools would miss them.
            warnings_seen = [line for line in (result.stdout + result.stderr).splitlines()
                             if 'WARNING:colcon' in line]
            assert not warnings_seen, '\n'.join(warnings_seen)
            install = workspace / 'install'
            builds[mode] = workspace, install, sourced_environment(install)
        return builds[mode]

    return build


@requires_colcon
@pytest.mark.parametrize('mode', BUILD_MODES)
def test_install_has_the_ros2_run_layout(colcon_build, mode, monkeypatch):
    workspace, install, env = colcon_build(mode)
    monkeypatch.setenv('AMENT_PREFIX_PATH', env['AMENT_PREFIX_PATH'])
    check_ros2_run_layout({package: install / package for package in PACKAGES})


def test_setup_sh_gives_the_venv_the_ros2_run_layout(monkeypatch):
    # scripts/setup.sh installs the markers, package.xml, config and launch files into the venv
    # prefix (links into the source tree), so `ros2 run` works with AMENT_PREFIX_PATH there.
    prefix = Path(sys.prefix)
    if not (prefix / '.setup-stamp').is_file():
        pytest.skip(f'not running in a venv made by scripts/setup.sh ({prefix})')
    monkeypatch.setenv('AMENT_PREFIX_PATH', str(prefix))
    check_ros2_run_layout(dict.fromkeys(PACKAGES, prefix))


def check_ros2_run_layout(prefixes):
    """Assert the layout ``ros2 run`` / ``ros2 launch`` need, for package -> install prefix."""
    from ament_index_python.packages import get_package_prefix
    for package, prefix in prefixes.items():
        share = prefix / 'share' / package
        assert (prefix / 'share' / 'ament_index' / 'resource_index' / 'packages'
                / package).is_file(), package
        assert (share / 'package.xml').read_bytes() == (
            SOURCE_SPACE / package / 'package.xml').read_bytes()
        for config in sorted((SOURCE_SPACE / package / 'config').glob('*.yaml')):
            installed = share / 'config' / config.name
            assert installed.read_bytes() == config.read_bytes(), installed
        # ros2launch finds <file> of `ros2 launch <package> <file>` by os.walk of share/<package>,
        # which does not follow links to directories: the files must be under real ones.
        walked = {name for _, _, names in os.walk(share) for name in names}
        for launch_file in sorted((SOURCE_SPACE / package / 'launch').glob('*.launch.py')):
            installed = share / 'launch' / launch_file.name
            assert installed.read_bytes() == launch_file.read_bytes(), installed
            assert launch_file.name in walked, f'os.walk of {share} misses {launch_file.name}'
        # ros2run.api.get_executable_path: the ament index gives the prefix, the executables
        # are the executable files in <prefix>/lib/<package>.
        assert Path(get_package_prefix(package)) == prefix
        lib = prefix / 'lib' / package
        # A package without console entry points (ehas_graph) gets no lib/<package>.
        executables = {path.name for path in (lib.iterdir() if lib.is_dir() else ())
                       if path.is_file() and path.stat().st_mode & stat.S_IXUSR}
        assert executables == set(console_scripts(package)), lib
        for executable in executables:
            shebang = (lib / executable).read_text(encoding='utf-8').splitlines()[0]
            interpreter = Path(shebang.removeprefix('#!').split()[0])
            assert os.access(interpreter, os.X_OK), f'{lib / executable}: {shebang}'


@requires_colcon
@pytest.mark.parametrize('mode', BUILD_MODES)
def test_sourced_install_imports_the_built_packages(colcon_build, mode):
    workspace, install, env = colcon_build(mode)
    probe = 'import importlib, sys; print(importlib.import_module(sys.argv[1]).__file__)'
    for package in PACKAGES:
        result = subprocess.run([sys.executable, '-c', probe, package], env=env,
                                capture_output=True, text=True, timeout=RUN_TIMEOUT, check=True)
        location = Path(result.stdout.strip())
        # The venv also has the repository's packages installed editable: the sourced install
        # must take precedence (a symlink install links to the build directory).
        expected = install / package if mode == 'copy' else workspace / 'build' / package
        assert location.is_relative_to(expected), f'{package} imported from {location}'
    # Package data: the realtime nodes' Fast DDS profile, beside the installed ros_domain.
    result = subprocess.run(
        [sys.executable, '-c', 'from ehas_graph.ros_domain import REALTIME_TRANSPORT_PROFILE as p;'
         ' print(p)'], env=env, capture_output=True, text=True, timeout=RUN_TIMEOUT, check=True)
    profile = Path(result.stdout.strip())
    # A symlink install links back to the (copied) source tree.
    expected = install / 'ehas_graph' if mode == 'copy' else workspace / 'src' / 'ehas_graph'
    assert profile.is_relative_to(expected), profile
    assert profile.read_bytes() == (
        SOURCE_SPACE / 'ehas_graph' / 'ehas_graph' / profile.name).read_bytes()


@requires_colcon
def test_installed_draw_surface_writes_a_png(colcon_build, tmp_path):
    workspace, install, env = colcon_build('copy')
    surface = tmp_path / 'surface.png'
    package = 'ehas_fuzzy_controller'
    executable = install / package / 'lib' / package / 'draw_surface'
    result = subprocess.run([str(executable), '--out', str(surface), '--points', '5'], env=env,
                            capture_output=True, text=True, timeout=RUN_TIMEOUT)
    assert result.returncode == 0, result.stderr
    assert surface.read_bytes()[:8] == b'\x89PNG\r\n\x1a\n'


@requires_colcon
def test_symlink_installed_plant_demo_answers_help(colcon_build):
    workspace, install, env = colcon_build('symlink')
    executable = install / 'ehas_plant' / 'lib' / 'ehas_plant' / 'plant_demo'
    result = subprocess.run([str(executable), '--help'], env=env, capture_output=True, text=True,
                            timeout=RUN_TIMEOUT)
    assert result.returncode == 0, result.stderr
    assert result.stdout.startswith('usage: plant_demo')


@requires_colcon
@pytest.mark.parametrize('mode', BUILD_MODES)
def test_ros2_launch_finds_every_launch_file_in_the_install(colcon_build, mode, ros2cli_venv):
    """The real ``ros2 launch ehas_bringup <file> --show-args`` with the sourced install."""
    workspace, install, env = colcon_build(mode)
    names = sorted(path.name for path in (SOURCE_SPACE / 'ehas_bringup' / 'launch').glob(
        '*.launch.py'))
    started = [subprocess.Popen([str(ros2cli_venv / 'bin' / 'ros2-clean'), 'launch',
                                 'ehas_bringup', name, '--show-args'], env=env,
                                stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
               for name in names]
    for name, proc in zip(names, started):
        output, _ = proc.communicate(timeout=RUN_TIMEOUT)
        assert proc.returncode == 0 and "'params_file':" in output, (name, output)
