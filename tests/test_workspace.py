"""The workspace itself: install layout, interfaces, package layering and dependencies, environment and the
network rule, README/CI contract."""
import ast
import configparser
import functools
import importlib.metadata
import importlib.util
import json
import os
import re
import shutil
import subprocess
import sys
import time
from pathlib import Path

import pytest

# A tier per test: the static layering and dependency rules are unit (`make test-fast` runs them), the rest system.
ROOT = Path(__file__).resolve().parents[1]
PYTHON_PACKAGES = ['vs_core', 'vs_graph', 'vs_sim', 'vs_controllers', 'vs_metrics', 'vs_perception', 'vs_bag', 'vs_report',
                   'vs_orchestrator']
PACKAGES = ['vs_interfaces', *PYTHON_PACKAGES]
WRAPPERS = {'vs-orchestrate': 'vs_orchestrator.cli', 'vs-bag': 'vs_bag.cli'}
# Top-level module prefixes of ROS code, besides every package in the ament index.
ROS_MODULE_PREFIXES = ('rclpy', 'rcl_', 'rosidl', 'ament_', 'launch', 'rosbag', 'rmw', 'tf2', 'mcap_ros2')
# Environment that ties a process to this checkout; dropped to get a clean start.
ENV_OWNED = ('VIRTUAL_ENV', 'AMENT_PREFIX_PATH', 'CMAKE_PREFIX_PATH', 'COLCON_PREFIX_PATH', 'PYTHONPATH',
             'LD_LIBRARY_PATH', '_ROS_WHEELS_BOOTSTRAP_COMPLETE', 'VS_ROOT', 'VS_VENV', 'ROS_LOG_DIR')


def _clean_env(**extra):
    env = {k: v for k, v in os.environ.items() if k not in ENV_OWNED}
    env['PATH'] = os.pathsep.join(p for p in env['PATH'].split(os.pathsep)
                                  if not p.startswith(str(ROOT)))
    env.update(extra)
    return env


def _parse_package(pkg):
    from catkin_pkg.package import parse_package
    return parse_package(str(ROOT / 'src' / pkg))


def _all_dependency_names(package):
    groups = ('build_depends', 'buildtool_depends', 'build_export_depends', 'buildtool_export_depends',
              'exec_depends', 'test_depends', 'doc_depends')
    return {dep.name for group in groups for dep in getattr(package, group)}


@functools.cache
def _imported_modules(path):
    """Top-level module names imported by a source file, including importlib/__import__ literals (parsed once
    per session: several tests read the same files)."""
    tree = ast.parse(path.read_text(), filename=str(path))
    names = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            names.update(alias.name.split('.')[0] for alias in node.names)
        elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
            names.add(node.module.split('.')[0])
        elif isinstance(node, ast.Call) and node.args and isinstance(node.args[0], ast.Constant):
            func = node.func
            name = func.attr if isinstance(func, ast.Attribute) else getattr(func, 'id', '')
            if name in ('import_module', '__import__') and isinstance(node.args[0].value, str):
                names.add(node.args[0].value.split('.')[0])
    return frozenset(names)


@functools.cache
def _ros_module_names():
    from ament_index_python.packages import get_packages_with_prefixes
    return frozenset(get_packages_with_prefixes()) - {'vs_core'}


def _is_ros_module(name, ament_packages):
    return name in ament_packages or name.startswith(ROS_MODULE_PREFIXES)


def _readme_commands():
    text = (ROOT / 'README.md').read_text()
    block = re.search(r'^```[^\n]*\n(.*?)^```', text, re.S | re.M)
    assert block, 'README.md has no fenced code block'
    return [line.strip() for line in block.group(1).splitlines()
            if line.strip() and not line.strip().startswith('#')]


# --- install layout -------------------------------------------------------------------------------

@pytest.mark.parametrize('pkg', PACKAGES)
@pytest.mark.system
def test_package_is_installed_in_isolated_prefix(pkg):
    from ament_index_python.packages import get_package_prefix, get_package_share_directory
    prefix = Path(get_package_prefix(pkg)).resolve()
    assert prefix == (ROOT / 'install' / pkg).resolve()
    share = Path(get_package_share_directory(pkg))
    assert (share / 'package.xml').read_text() == (ROOT / 'src' / pkg / 'package.xml').read_text()


@pytest.mark.parametrize('pkg', PYTHON_PACKAGES)
@pytest.mark.system
def test_python_package_imports_from_install_with_its_executables(pkg):
    spec = importlib.util.find_spec(pkg)
    assert spec is not None, f'{pkg} not importable: is scripts/ros-env.sh sourced?'
    assert Path(spec.origin).resolve().is_relative_to((ROOT / 'install' / pkg).resolve()), spec.origin
    for entry in importlib.metadata.distribution(pkg).entry_points.select(group='console_scripts'):
        exe = ROOT / 'install' / pkg / 'lib' / pkg / entry.name
        assert exe.is_file() and os.access(exe, os.X_OK), f'ros2 run {pkg} {entry.name}: {exe} missing'


@pytest.mark.system
def test_vs_core_ships_data_yaml(tmp_path):
    """package_data really carries vs_core/data/*.yaml: build a copy with a probe file."""
    copy = tmp_path / 'vs_core'
    shutil.copytree(ROOT / 'src' / 'vs_core', copy, ignore=shutil.ignore_patterns('__pycache__'))
    (copy / 'vs_core' / 'data').mkdir(exist_ok=True)
    (copy / 'vs_core' / 'data' / 'zz_probe.yaml').write_text('probe: 1\n')
    subprocess.run([sys.executable, 'setup.py', '-q', 'build_py', '--build-lib', str(tmp_path / 'lib')],
                   cwd=copy, check=True, capture_output=True)
    assert (tmp_path / 'lib' / 'vs_core' / 'data' / 'zz_probe.yaml').is_file()
    installed = Path(importlib.util.find_spec('vs_core').origin).parent / 'data'
    for src_yaml in (ROOT / 'src' / 'vs_core' / 'vs_core' / 'data').glob('*.yaml'):
        assert (installed / src_yaml.name).read_text() == src_yaml.read_text()


# --- interfaces -----------------------------------------------------------------------------------

def _roundtrip(msg):
    from rclpy.serialization import deserialize_message, serialize_message
    data = serialize_message(msg)
    assert isinstance(data, bytes) and data
    return deserialize_message(data, type(msg))


@pytest.mark.system
def test_feature_points_fields_and_roundtrip():
    from vs_interfaces.msg import FeaturePoints
    assert FeaturePoints.get_fields_and_field_types() == {
        'header': 'std_msgs/Header', 'episode': 'uint32', 'iteration': 'uint32',
        'u': 'sequence<double>', 'v': 'sequence<double>', 'depth': 'sequence<double>'}
    msg = FeaturePoints(episode=3, iteration=41, u=[-120.5, 0.0, 88.25], v=[10.0, -3.5, 0.125])
    msg.header.frame_id = 'camera_optical'
    msg.header.stamp.sec, msg.header.stamp.nanosec = 12, 345_000_000
    back = _roundtrip(msg)
    assert back == msg and list(back.depth) == []
    msg.depth = [1.0, 1.5, 2.25]
    assert list(_roundtrip(msg).depth) == [1.0, 1.5, 2.25]


@pytest.mark.system
def test_episode_result_fields_and_roundtrip():
    from vs_interfaces.msg import EpisodeResult
    expected = {
        'header': 'std_msgs/Header', 'episode': 'uint32', 'method': 'string', 'task': 'string',
        'value': 'double', 'noise_px': 'double', 'depth_mode': 'string', 'trial': 'uint32',
        'seed': 'uint64', 'iterations': 'uint32', 'final_error_px': 'double',
        'final_error_true_px': 'double', 'max_feature_excursion_px': 'double',
        'max_camera_excursion_m': 'double', 'max_camera_rotation_deg': 'double', 'halt_reason': 'string',
        'missed_measurements': 'uint32', 'unmatched_features': 'uint32', 'stale_answers': 'uint32',
        'max_joint_speed_rad_s': 'double', 'joint_path_length_rad': 'double', 'max_jacobian_condition': 'double',
        'min_joint_limit_margin_rad': 'double', 'scaled_step_fraction': 'double'}
    assert EpisodeResult.get_fields_and_field_types() == expected
    msg = EpisodeResult(episode=7, method='pcsh', task='t1', value=90.0, noise_px=0.5,
                        depth_mode='true', trial=2, seed=2**63 + 5, iterations=150, final_error_px=0.3,
                        final_error_true_px=0.1, max_feature_excursion_px=310.0,
                        max_camera_excursion_m=0.42, max_camera_rotation_deg=91.5,
                        halt_reason='success', missed_measurements=3, unmatched_features=1, stale_answers=2,
                        max_joint_speed_rad_s=1.5, joint_path_length_rad=2.25, max_jacobian_condition=12.5,
                        min_joint_limit_margin_rad=0.75, scaled_step_fraction=0.125)
    assert _roundtrip(msg) == msg


@pytest.mark.system
def test_controller_status_codes_and_roundtrip():
    from vs_interfaces.msg import ControllerStatus
    names = ['OK', 'WAITING_FOR_GOAL', 'WAITING_FOR_CAMERA_INFO', 'STALE_INPUT', 'MALFORMED_INPUT',
             'LAW_FAILURE', 'HALTED_SUCCESS']
    codes = {name: getattr(ControllerStatus, name) for name in names}
    assert codes['OK'] == 0 and len(set(codes.values())) == len(names)
    msg = ControllerStatus(code=ControllerStatus.STALE_INPUT, method='ibvs', episode=1, iteration=9,
                           error_px=float('nan'), message='features older than 0.5 s')
    back = _roundtrip(msg)
    assert back.code == ControllerStatus.STALE_INPUT and back.message == msg.message
    assert back.error_px != back.error_px  # NaN survives


@pytest.mark.system
def test_start_episode_service_roundtrip():
    from vs_interfaces.srv import StartEpisode
    assert StartEpisode.Request.get_fields_and_field_types() == {
        'episode': 'uint32', 'method': 'string', 'task': 'string', 'value': 'double', 'noise_px': 'double',
        'depth_mode': 'string', 'trial': 'uint32', 'base_seed': 'uint64', 'seed': 'uint64',
        'max_iterations': 'uint32', 'success_px': 'double', 'steady_iterations': 'uint32', 'steady_px': 'double',
        'retreat_m': 'double', 'fov_px': 'double'}
    assert StartEpisode.Response.get_fields_and_field_types() == {'accepted': 'boolean', 'message': 'string'}
    request = StartEpisode.Request(episode=4, method='pcsh', task='t2', value=0.2, noise_px=1.0,
                                   depth_mode='goal', trial=3, base_seed=7, seed=2**64 - 1, max_iterations=300,
                                   success_px=0.5, steady_iterations=4, steady_px=0.05, retreat_m=8.0, fov_px=2500.0)
    assert _roundtrip(request) == request
    response = StartEpisode.Response(accepted=False, message='unknown task')
    assert _roundtrip(response) == response


@pytest.mark.system
def test_feature_points_travel_over_a_private_domain(ros_domain_id):
    import rclpy
    from rclpy.context import Context
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.qos import QoSProfile, ReliabilityPolicy
    from vs_interfaces.msg import FeaturePoints

    qos = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE)
    context = Context()
    rclpy.init(context=context)
    try:
        assert context.get_domain_id() == ros_domain_id
        pub_node = rclpy.create_node('fp_pub', context=context)
        sub_node = rclpy.create_node('fp_sub', context=context)
        received = []
        sub_node.create_subscription(FeaturePoints, 'features', received.append, qos)
        publisher = pub_node.create_publisher(FeaturePoints, 'features', qos)
        executor = SingleThreadedExecutor(context=context)
        executor.add_node(pub_node)
        executor.add_node(sub_node)
        sent = FeaturePoints(episode=1, iteration=2, u=[1.0, -2.0], v=[3.0, 4.5], depth=[0.5, 0.75])
        deadline = time.monotonic() + 10.0
        while publisher.get_subscription_count() == 0 and time.monotonic() < deadline:
            executor.spin_once(timeout_sec=0.05)
        publisher.publish(sent)
        while not received and time.monotonic() < deadline:
            executor.spin_once(timeout_sec=0.05)
        assert received == [sent]
        executor.shutdown()
        pub_node.destroy_node()
        sub_node.destroy_node()
    finally:
        rclpy.shutdown(context=context)


# --- package manifests and dependency rules -------------------------------------------------------

@pytest.mark.parametrize('pkg', PACKAGES)
@pytest.mark.system
def test_package_manifest_is_valid(pkg):
    package = _parse_package(pkg)
    package.validate()
    assert package.name == pkg
    assert [str(lic) for lic in package.licenses] == ['Apache-2.0']
    assert all(m.email.endswith('@vs-workbench.dev') for m in package.maintainers)
    expected = 'ament_cmake' if pkg == 'vs_interfaces' else 'ament_python'
    assert package.get_build_type() == expected


@pytest.mark.parametrize('pkg', PYTHON_PACKAGES)
@pytest.mark.system
def test_python_package_skeleton(pkg):
    base = ROOT / 'src' / pkg
    assert (base / 'resource' / pkg).is_file()
    docstring = ast.get_docstring(ast.parse((base / pkg / '__init__.py').read_text()))
    assert docstring and '\n' not in docstring.strip()
    cfg = configparser.ConfigParser()
    cfg.read(base / 'setup.cfg')
    assert cfg['develop']['script_dir'] == cfg['install']['install_scripts'] == f'$base/lib/{pkg}'
    setup_call = next(node for node in ast.walk(ast.parse((base / 'setup.py').read_text()))
                      if isinstance(node, ast.Call) and getattr(node.func, 'id', '') == 'setup')
    keywords = {kw.arg: kw.value for kw in setup_call.keywords}
    assert ast.literal_eval(keywords['extras_require']) == {'test': ['pytest']}


NODE_PACKAGE_DEPENDENCIES = frozenset({'vs_graph', 'vs_core', 'vs_interfaces'})
ALLOWED_DEPENDENCIES = {
    'vs_orchestrator': frozenset({'vs_report', 'vs_bag', 'vs_sim', 'vs_controllers', 'vs_metrics', 'vs_perception',
                                  'vs_graph', 'vs_core', 'vs_interfaces'}),
    'vs_bag': frozenset({'vs_controllers', 'vs_metrics', 'vs_graph', 'vs_core', 'vs_interfaces'}),
    'vs_report': frozenset({'vs_core'}),
    'vs_sim': NODE_PACKAGE_DEPENDENCIES,
    'vs_controllers': NODE_PACKAGE_DEPENDENCIES,
    'vs_metrics': NODE_PACKAGE_DEPENDENCIES,
    'vs_perception': NODE_PACKAGE_DEPENDENCIES,
    'vs_graph': frozenset({'vs_core', 'vs_interfaces'}),
    'vs_core': frozenset(),
    'vs_interfaces': frozenset(),
}
"""The project's packages each package may import and declare, besides itself: the tools over the nodes, the nodes
over vs_graph, everything over vs_core. Nothing imports vs_orchestrator; vs_controllers never imports vs_sim."""
ROS_FREE_PACKAGES = ('vs_core',)
"""Packages that import and declare no ROS package (the batch engine and the unit tier run without ROS)."""
ROSDEP_KEYS = {
    'numpy': 'python3-numpy', 'yaml': 'python3-yaml', 'cv2': 'python3-opencv', 'pandas': 'python3-pandas',
    'matplotlib': 'python3-matplotlib', 'tqdm': 'python3-tqdm', 'setuptools': 'python3-setuptools',
    'rosbags': 'python3-rosbags-pip', 'PIL': 'python3-pil',
}
"""Third-party module -> its rosdep key in rosdistro's rosdep/python.yaml. A ROS package is its own key."""
PIP_ONLY = ('pyarrow', 'mcap', 'lz4', 'zstandard', 'distributed', 'pinocchio')
"""Modules rosdistro has no key for: a package.xml says so in a comment `<!-- name: pip only ... -->`."""


def _imports_by_module(paths):
    """{top-level module: [files that import it]} over the source files ``paths``."""
    found = {}
    for path in paths:
        for name in _imported_modules(path):
            found.setdefault(name, []).append(str(path.relative_to(ROOT)))
    return found


@pytest.mark.unit
@pytest.mark.parametrize('pkg', PACKAGES)
def test_package_imports_and_declares_only_the_allowed_project_packages(pkg):
    """The layering, from the AST of every module (imports inside functions too) and from package.xml."""
    allowed = ALLOWED_DEPENDENCIES[pkg] | {pkg}
    imports = _imports_by_module((ROOT / 'src' / pkg).rglob('*.py'))
    declared = _all_dependency_names(_parse_package(pkg))
    wrong = [f'imports {m} ({", ".join(files)})' for m, files in sorted(imports.items())
             if m in PACKAGES and m not in allowed]
    wrong += [f'package.xml declares {m}' for m in sorted(declared & set(PACKAGES) - allowed)]
    if pkg in ROS_FREE_PACKAGES:
        ament_packages = _ros_module_names()
        wrong += [f'imports the ROS module {m} ({", ".join(files)})' for m, files in sorted(imports.items())
                  if m not in PACKAGES and _is_ros_module(m, ament_packages)]
        wrong += [f'package.xml declares the ROS package {n}' for n in sorted(declared)
                  if not n.startswith('python3-') or _is_ros_module(n, ament_packages)]
    assert not wrong, f'{pkg}: ' + '; '.join(wrong)


@pytest.mark.unit
@pytest.mark.parametrize('pkg', PYTHON_PACKAGES)
def test_package_declares_every_module_it_imports(pkg):
    """So that `rosdep install --from-paths src` brings what the code imports: its code's imports as exec
    dependencies, setup.py's as build tools, by ROSDEP_KEYS; a PIP_ONLY module in a comment."""
    base = ROOT / 'src' / pkg
    package = _parse_package(pkg)
    manifest = (base / 'package.xml').read_text()
    ros_packages = _ros_module_names() | set(PACKAGES)
    groups = [
        ('exec_depend', {d.name for d in package.exec_depends},
         _imports_by_module(p for p in base.rglob('*.py') if p != base / 'setup.py')),
        ('buildtool_depend', {d.name for d in package.build_depends + package.buildtool_depends},
         _imports_by_module([base / 'setup.py'])),
    ]
    missing = []
    for tag, keys, imports in groups:
        for module, files in sorted(imports.items()):
            where = ', '.join(files)
            if module == pkg or module in sys.stdlib_module_names:
                continue
            if module in PIP_ONLY:
                if not re.search(rf'<!--\s*{module}: pip only', manifest):
                    missing.append(f'a comment <!-- {module}: pip only ... --> ({where})')
            elif module in ROSDEP_KEYS or module in ros_packages:
                key = ROSDEP_KEYS.get(module, module)
                if key not in keys:
                    missing.append(f'<{tag}>{key}</{tag}> ({where})')
            else:
                missing.append(f'{module} ({where}) is in neither ROSDEP_KEYS nor PIP_ONLY: look its key up in rosdistro')
    assert not missing, f'src/{pkg}/package.xml lacks: ' + '; '.join(missing)

@pytest.mark.system
def test_importing_all_of_vs_core_loads_no_ros_module():
    probe = (
        'import json, pkgutil, sys, importlib\n'
        'before = set(sys.modules)\n'
        'import vs_core\n'
        'for info in pkgutil.walk_packages(vs_core.__path__, "vs_core."):\n'
        '    importlib.import_module(info.name)\n'
        'print(json.dumps(sorted({m.split(".")[0] for m in set(sys.modules) - before})))\n')
    out = subprocess.run([sys.executable, '-c', probe], check=True, capture_output=True, text=True)
    loaded = json.loads(out.stdout.splitlines()[-1])
    ament_packages = _ros_module_names()
    assert [m for m in loaded if _is_ros_module(m, ament_packages)] == []


SPEC_CITATION = re.compile(r'docs/spec\.md((?:,?\s*"[^"\n]+")+)')


@pytest.mark.unit
def test_every_citation_of_the_spec_finds_its_section():
    """A section that code, tests, configs or docs cite (docs/spec.md, then its name in quotes) is a heading there."""
    headings = set(re.findall(r'^#+ (.+?)\s*$', (ROOT / 'docs' / 'spec.md').read_text(), re.M))
    files = [p for top in ('src', 'tests', 'configs', 'docs') for p in (ROOT / top).rglob('*')
             if p.is_file() and p.suffix in ('.py', '.yaml', '.msg', '.srv', '.md') and p.name != 'spec.md']
    cited, unknown = 0, []
    for path in [*files, ROOT / 'README.md']:
        for match in SPEC_CITATION.finditer(path.read_text()):
            for section in re.findall(r'"([^"]+)"', match.group(1)):
                cited += 1
                if section not in headings:
                    unknown.append(f'{path.relative_to(ROOT)}: "{section}"')
    assert cited and not unknown, unknown


# --- environment ----------------------------------------------------------------------------------

@pytest.mark.parametrize('inherited', [{}, {'_ROS_WHEELS_BOOTSTRAP_COMPLETE': '1', 'LD_LIBRARY_PATH': ''}],
                         ids=['clean', 'guard-without-library-path'])
@pytest.mark.system
def test_env_script_gives_a_working_ros_environment(inherited):
    probe = ('import json, os, rclpy.serialization as s\n'
             'from vs_interfaces.msg import FeaturePoints\n'
             'm = FeaturePoints(u=[1.0], v=[2.0])\n'
             'ok = s.deserialize_message(s.serialize_message(m), FeaturePoints) == m\n'
             'print(json.dumps([ok, os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"]]))\n')
    env = _clean_env(**inherited)
    env.pop('ROS_AUTOMATIC_DISCOVERY_RANGE', None)
    script = 'set -euo pipefail; source scripts/ros-env.sh; source scripts/ros-env.sh; python -c "$1"'
    out = subprocess.run(['bash', '-c', script, 'bash', probe], cwd=ROOT, env=env, check=True, capture_output=True, text=True)
    assert json.loads(out.stdout.splitlines()[-1]) == [True, 'LOCALHOST']


RANGE = 'ROS_AUTOMATIC_DISCOVERY_RANGE'
PROGRAM_PROBE = ('import importlib, os, runpy, sys\n'
                 'target = sys.argv[1]\n'
                 'runpy.run_path(target, run_name="probe") if target.endswith(".py") else importlib.import_module(target)\n'
                 f'print(os.environ.get("{RANGE}"))\n')
PYTEST_PROBE = f'''import os, subprocess, sys
from pathlib import Path

import pytest

pytestmark = pytest.mark.system


def test_a_started_process_sees_the_rule():
    child = 'import os; print(os.environ.get("{RANGE}"))'
    seen = subprocess.run([sys.executable, '-c', child], check=True, capture_output=True, text=True).stdout
    Path(os.environ['VS_PROBE_OUT']).write_text(seen.strip())
'''


def _env_without_range(**extra):
    env = {k: v for k, v in os.environ.items() if k not in (RANGE, 'PYTEST_ADDOPTS')}
    env.update(extra)
    return env


def _is_main_guard(node):
    return isinstance(node, ast.If) and ast.unparse(node.test).replace("'", '"') == '__name__ == "__main__"'


def _programs_that_may_load_ros():
    """Python programs that may load rclpy: benchmarks/*.py and modules of src/ with a __main__ block that import
    (anywhere in them) a ROS module or a project package other than vs_core. Module names or benchmark paths."""
    ament_packages = _ros_module_names()
    candidates = [(path, str(path.relative_to(ROOT))) for path in sorted((ROOT / 'benchmarks').glob('*.py'))]
    for path in sorted((ROOT / 'src').glob('*/*/**/*.py')):
        if any(_is_main_guard(node) for node in ast.parse(path.read_text()).body):
            candidates.append((path, '.'.join(path.relative_to(ROOT / 'src').with_suffix('').parts[1:])))
    return [name for path, name in candidates
            if any(m != 'vs_core' and (m in PACKAGES or _is_ros_module(m, ament_packages)) for m in _imported_modules(path))]


@pytest.mark.system
def test_every_program_that_may_load_ros_defaults_the_network_rule():
    """Started with the variable unset, each such program has set LOCALHOST once its module code has run (before its
    main can initialise rclpy). scripts/ros-env.sh: test_env_script_gives_a_working_ros_environment."""
    programs = _programs_that_may_load_ros()
    assert {'vs_orchestrator.cli', 'vs_bag.cli'} <= set(programs), programs
    seen = {}
    for program in programs:
        out = subprocess.run([sys.executable, '-c', PROGRAM_PROBE, program], cwd=ROOT, env=_env_without_range(),
                             check=True, capture_output=True, text=True)
        seen[program] = out.stdout.splitlines()[-1]
    assert seen == dict.fromkeys(programs, 'LOCALHOST')


@pytest.mark.system
def test_makefile_recipes_default_the_network_rule():
    """`make run`, `make test` and `make bench` (and .ci/run through `make test`) start their processes with it."""
    probe = f'vs-probe-range: ; @printf "%s\\n" "$${RANGE}"'
    out = subprocess.run(['make', '-s', '--no-print-directory', '--eval', probe, 'vs-probe-range'], cwd=ROOT,
                         env=_env_without_range(), check=True, capture_output=True, text=True)
    assert out.stdout.splitlines() == ['LOCALHOST']


@pytest.mark.system
@pytest.mark.parametrize('preset', [None, 'SUBNET'], ids=['unset', 'subnet'])
def test_a_pytest_session_gives_its_processes_the_network_rule(tmp_path, preset):
    """A session of this suite (a copy of its conftest.py and pytest.ini) started without the variable gives LOCALHOST
    to the processes its tests start; started with another value it refuses to run any test (exit code 4)."""
    shutil.copy(ROOT / 'tests' / 'conftest.py', tmp_path)
    shutil.copy(ROOT / 'pytest.ini', tmp_path)
    (tmp_path / 'test_probe.py').write_text(PYTEST_PROBE)
    seen = tmp_path / 'seen'
    env = _env_without_range(VS_PROBE_OUT=str(seen), **({RANGE: preset} if preset else {}))
    proc = subprocess.run([sys.executable, '-m', 'pytest', '-q', '-p', 'no:cacheprovider', 'test_probe.py'],
                          cwd=tmp_path, env=env, capture_output=True, text=True, timeout=300)
    if preset is None:
        assert proc.returncode == 0, proc.stdout + proc.stderr
        assert seen.read_text() == 'LOCALHOST'
    else:
        assert proc.returncode == 4, proc.stdout + proc.stderr
        assert f'{RANGE}={preset!r}' in proc.stdout + proc.stderr and not seen.exists()

@pytest.mark.parametrize('name', sorted(WRAPPERS))
@pytest.mark.system
def test_wrapper_sources_env_script_and_runs_module(name):
    wrapper = ROOT / '.venv' / 'bin' / name
    assert wrapper.is_file() and os.access(wrapper, os.X_OK)
    text = wrapper.read_text()
    assert f'source "{ROOT}/scripts/ros-env.sh"' in text
    assert re.search(rf'^exec "\$VS_VENV/bin/python" -m {re.escape(WRAPPERS[name])} "\$@"$', text, re.M)
    subprocess.run(['bash', '-n', str(wrapper)], check=True)


# --- README / CI contract -------------------------------------------------------------------------

@pytest.mark.system
def test_readme_starts_with_the_two_commands_ci_and_makefile_use():
    commands = _readme_commands()
    assert commands == ['make run', 'make test']
    makefile = (ROOT / 'Makefile').read_text()
    phony = re.search(r'^\.PHONY:(.*)$', makefile, re.M).group(1).split()
    for command in commands:
        target = command.split()[1]
        assert re.search(rf'^{target}:', makefile, re.M) and target in phony, target
    ci = ROOT / '.ci' / 'run'
    assert os.access(ci, os.X_OK)
    lines = [line.strip() for line in ci.read_text().splitlines()]
    assert lines[0].startswith('#!') and 'set -euo pipefail' in lines
    steps = [line for line in lines[1:] if line and not line.startswith(('#', 'set ', 'cd '))]
    assert steps == ['make test']


# --- clean clone (slow, opt-in) -------------------------------------------------------------------

@pytest.mark.slow
@pytest.mark.skipif(os.environ.get('VS_CLEAN_CLONE_TEST') != '1', reason='set VS_CLEAN_CLONE_TEST=1 (minutes)')
@pytest.mark.system
def test_clean_clone_sets_up_from_scratch(tmp_path):
    """Clone HEAD (of VS_CLEAN_CLONE_SOURCE, default this repo) and run the set-up with a fresh venv."""
    source = os.environ.get('VS_CLEAN_CLONE_SOURCE', str(ROOT))
    clone = tmp_path / 'clone'
    subprocess.run(['git', 'clone', '-q', source, str(clone)], check=True)
    env = _clean_env()
    subprocess.run(['make', 'setup'], cwd=clone, env=env, check=True, timeout=1800)
    assert (clone / 'install' / 'vs_interfaces' / 'share' / 'vs_interfaces' / 'package.xml').is_file()
    for name in WRAPPERS:
        assert os.access(clone / '.venv' / 'bin' / name, os.X_OK)
    probe = 'source scripts/ros-env.sh && python -c "from vs_interfaces.msg import FeaturePoints"'
    subprocess.run(['bash', '-c', probe], cwd=clone, env=env, check=True)
    relock = subprocess.run([str(clone / '.venv' / 'bin' / 'python'), 'scripts/lock.py'], cwd=clone, env=env,
                            check=True, capture_output=True, text=True).stdout
    assert relock == (clone / 'requirements.lock').read_text(), 'the lock does not reproduce its venv'
    assert subprocess.run(['make', '-q', 'setup'], cwd=clone, env=env).returncode == 0
