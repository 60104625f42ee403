"""The workspace itself: install layout, interfaces, dependency rules, environment, README/CI contract."""
import ast
import configparser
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

pytestmark = pytest.mark.system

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


def _imported_modules(path):
    """Top-level module names imported by a source file, including importlib/__import__ literals."""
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
    return names


def _ros_module_names():
    from ament_index_python.packages import get_packages_with_prefixes
    return set(get_packages_with_prefixes()) - {'vs_core'}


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
def test_package_is_installed_in_isolated_prefix(pkg):
    from ament_index_python.packages import get_package_prefix, get_package_share_directory
    prefix = Path(get_package_prefix(pkg)).resolve()
    assert prefix == (ROOT / 'install' / pkg).resolve()
    share = Path(get_package_share_directory(pkg))
    assert (share / 'package.xml').read_text() == (ROOT / 'src' / pkg / 'package.xml').read_text()


@pytest.mark.parametrize('pkg', PYTHON_PACKAGES)
def test_python_package_imports_from_install_with_its_executables(pkg):
    spec = importlib.util.find_spec(pkg)
    assert spec is not None, f'{pkg} not importable: is scripts/ros-env.sh sourced?'
    assert Path(spec.origin).resolve().is_relative_to((ROOT / 'install' / pkg).resolve()), spec.origin
    for entry in importlib.metadata.distribution(pkg).entry_points.select(group='console_scripts'):
        exe = ROOT / 'install' / pkg / 'lib' / pkg / entry.name
        assert exe.is_file() and os.access(exe, os.X_OK), f'ros2 run {pkg} {entry.name}: {exe} missing'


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


def test_episode_result_fields_and_roundtrip():
    from vs_interfaces.msg import EpisodeResult
    expected = {
        'header': 'std_msgs/Header', 'episode': 'uint32', 'method': 'string', 'task': 'string',
        'value': 'double', 'noise_px': 'double', 'depth_mode': 'string', 'trial': 'uint32',
        'seed': 'uint64', 'iterations': 'uint32', 'final_error_px': 'double',
        'final_error_true_px': 'double', 'max_feature_excursion_px': 'double',
        'max_camera_excursion_m': 'double', 'max_camera_rotation_deg': 'double', 'halt_reason': 'string'}
    assert EpisodeResult.get_fields_and_field_types() == expected
    msg = EpisodeResult(episode=7, method='pcsh', task='t1', value=90.0, noise_px=0.5,
                        depth_mode='true', trial=2, seed=2**63 + 5, iterations=150, final_error_px=0.3,
                        final_error_true_px=0.1, max_feature_excursion_px=310.0,
                        max_camera_excursion_m=0.42, max_camera_rotation_deg=91.5,
                        halt_reason='success')
    assert _roundtrip(msg) == msg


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
def test_package_manifest_is_valid(pkg):
    package = _parse_package(pkg)
    package.validate()
    assert package.name == pkg
    assert [str(lic) for lic in package.licenses] == ['Apache-2.0']
    assert all(m.email.endswith('@vs-workbench.dev') for m in package.maintainers)
    expected = 'ament_cmake' if pkg == 'vs_interfaces' else 'ament_python'
    assert package.get_build_type() == expected


@pytest.mark.parametrize('pkg', PYTHON_PACKAGES)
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


def test_vs_controllers_never_depends_on_vs_sim():
    assert 'vs_sim' not in _all_dependency_names(_parse_package('vs_controllers'))
    for path in (ROOT / 'src' / 'vs_controllers').rglob('*.py'):
        assert 'vs_sim' not in _imported_modules(path), path


def test_vs_core_manifest_has_no_ros_dependency():
    ament_packages = _ros_module_names()
    names = _all_dependency_names(_parse_package('vs_core'))
    assert 'python3-numpy' in names
    assert all(n.startswith('python3-') and not _is_ros_module(n, ament_packages) for n in names), names


def test_vs_core_sources_import_no_ros_module():
    ament_packages = _ros_module_names()
    offenders = {}
    for path in (ROOT / 'src' / 'vs_core').rglob('*.py'):
        bad = sorted(n for n in _imported_modules(path) if _is_ros_module(n, ament_packages))
        if bad:
            offenders[str(path.relative_to(ROOT))] = bad
    assert not offenders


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


# --- environment ----------------------------------------------------------------------------------

@pytest.mark.parametrize('inherited', [{}, {'_ROS_WHEELS_BOOTSTRAP_COMPLETE': '1', 'LD_LIBRARY_PATH': ''}],
                         ids=['clean', 'guard-without-library-path'])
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


def test_network_rule_holds_in_this_session():
    assert os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] == 'LOCALHOST'


@pytest.mark.parametrize('name', sorted(WRAPPERS))
def test_wrapper_sources_env_script_and_runs_module(name):
    wrapper = ROOT / '.venv' / 'bin' / name
    assert wrapper.is_file() and os.access(wrapper, os.X_OK)
    text = wrapper.read_text()
    assert f'source "{ROOT}/scripts/ros-env.sh"' in text
    assert re.search(rf'^exec "\$VS_VENV/bin/python" -m {re.escape(WRAPPERS[name])} "\$@"$', text, re.M)
    subprocess.run(['bash', '-n', str(wrapper)], check=True)


# --- README / CI contract -------------------------------------------------------------------------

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
