"""Package hygiene: ament_python layout, generated files in sync, lint (as ROS templates do)."""

from pathlib import Path
import re
import subprocess
import sys

from catkin_pkg.package import parse_package

from swg_actuator.cli import presets

ROOT = Path(__file__).resolve().parents[1]
EXECUTABLES = ('sim_node', 'controller_node', 'setpoint_node', 'analyzer_node',
               'analyze_bag', 'sweep')


def test_package_xml_is_format_3_ament_python_with_rosdep_keys():
    pkg = parse_package(str(ROOT / 'package.xml'))
    assert pkg.package_format == 3
    assert pkg.name == 'swg_actuator'
    assert pkg.get_build_type() == 'ament_python'
    deps = {d.name for d in pkg.exec_depends}
    for key in ('rclpy', 'sensor_msgs', 'std_msgs', 'geometry_msgs', 'diagnostic_msgs',
                'std_srvs', 'rosgraph_msgs', 'python3-numpy', 'python3-scipy', 'python3-yaml'):
        assert key in deps, key


def test_ament_python_layout():
    assert (ROOT / 'resource' / 'swg_actuator').is_file()
    cfg = (ROOT / 'setup.cfg').read_text()
    assert 'script_dir=$base/lib/swg_actuator' in cfg
    assert 'install_scripts=$base/lib/swg_actuator' in cfg
    setup = (ROOT / 'setup.py').read_text()
    for exe in EXECUTABLES:
        assert re.search(rf"'{exe} = swg_actuator\.[\w.]+:main'", setup), exe


def test_config_presets_and_readme_tables_match_the_schema(tmp_path):
    # --check compares the generated files with the ones on disk and writes nothing.
    rc = presets.main(['--write', str(ROOT / 'config'), '--readme', str(ROOT / 'README.md'),
                       '--check'])
    assert rc == 0, 'run: python -m swg_actuator.cli.presets --write config --readme README.md'


def test_core_imports_no_ros():
    """The physics/analysis core must not import rclpy or message packages."""
    core = ['schema.py', 'scenario.py', 'model', 'control', 'analysis', 'bag', 'study']
    pattern = re.compile(r'^\s*(from|import)\s+(rclpy|\w+_msgs|std_srvs|rosgraph_msgs)\b',
                         re.MULTILINE)
    offenders = []
    for entry in core:
        path = ROOT / 'swg_actuator' / entry
        files = [path] if path.is_file() else sorted(path.rglob('*.py'))
        offenders += [str(f.relative_to(ROOT)) for f in files if pattern.search(f.read_text())]
    assert offenders == []


def test_flake8_and_docstrings_clean():
    targets = [str(ROOT / p) for p in ('swg_actuator', 'test', 'bench', 'launch', 'setup.py')
               if (ROOT / p).exists()]
    proc = subprocess.run([sys.executable, '-m', 'flake8', *targets], cwd=ROOT,
                          capture_output=True, text=True)
    assert proc.returncode == 0, proc.stdout[-4000:] + proc.stderr[-2000:]


def test_launch_file_parses_and_starts_the_four_nodes():
    """launch/launch_ros are not installable here; check what a Jazzy install will run."""
    import ast
    text = (ROOT / 'launch' / 'swg_loop.launch.py').read_text()
    tree = ast.parse(text)
    assert any(isinstance(n, ast.FunctionDef) and n.name == 'generate_launch_description'
               for n in tree.body)
    for exe in EXECUTABLES[:4]:
        assert f"executable='{exe}'" in text, exe


#: Non-ROS rosdep keys of package.xml, each checked on 2026-12-15 against rosdistro's
#: rosdep/python.yaml (ros/rosdistro master): a key rosdep cannot resolve stops
#: `rosdep install` for the whole workspace.  ROS package names (rclpy, xacro, ...)
#: resolve through the distribution file instead.
ROSDEP_PYTHON_KEYS = {'python3-numpy', 'python3-scipy', 'python3-numba', 'python3-yaml',
                      'python3-matplotlib', 'python3-tqdm', 'python3-lxml',
                      'mcap-ros2-support', 'python3-pytest', 'python3-rosbags-pip'}


def test_rosdep_keys_are_ones_rosdistro_has():
    pkg = parse_package(str(ROOT / 'package.xml'))
    deps = {d.name for d in pkg.exec_depends + pkg.test_depends}
    python_keys = {d for d in deps if d.startswith('python3-') or d.endswith('-pip')
                   or d == 'mcap-ros2-support'}
    assert python_keys <= ROSDEP_PYTHON_KEYS, python_keys - ROSDEP_PYTHON_KEYS
    assert 'python3-mcap-ros2-support-pip' not in deps      # no such key in rosdistro
    for key in ('mcap-ros2-support', 'xacro', 'urdfdom_py', 'python3-lxml'):
        assert key in deps, key


def _launch_tree():
    import ast
    return ast.parse((ROOT / 'launch' / 'swg_loop.launch.py').read_text())


def test_launch_file_declares_record_and_bag_dir_and_checks_the_preset():
    import ast
    tree = _launch_tree()
    declared = {c.args[0].value for c in ast.walk(tree)
                if isinstance(c, ast.Call) and getattr(c.func, 'id', '') ==
                'DeclareLaunchArgument'}
    assert {'preset', 'waveform', 'record', 'bag_dir'} <= declared
    called = {getattr(c.func, 'id', '') for c in ast.walk(tree) if isinstance(c, ast.Call)}
    # The rules are the helpers tested below, not code of the launch file's own.
    assert {'preset_files', 'analyzer_parameters'} <= called


def test_launch_preset_refused_with_the_list():
    import pytest
    from swg_actuator.nodes.launch_args import available_presets, preset_files
    presets = available_presets(ROOT / 'config')
    assert 'article_nominal' in presets and 'controllers' not in presets
    gear, ctrl = preset_files(ROOT / 'config', 'article_nominal')
    assert gear.endswith('config/article_nominal.yaml')
    assert ctrl.endswith('config/controller_article_nominal.yaml')
    with pytest.raises(ValueError) as err:
        preset_files(ROOT / 'config', 'article_nominl')
    text = str(err.value)
    assert text.startswith("preset = 'article_nominl' refused: no such preset")
    assert all(p in text for p in presets) and 'did you mean article_nominal' in text


def test_launch_record_and_bag_dir():
    import pytest
    from swg_actuator.nodes.launch_args import analyzer_parameters
    assert analyzer_parameters('false', '/tmp/x') == {'record': False}
    assert analyzer_parameters('true', '') == {'record': True}     # analyzer's ./swg_bags
    p = analyzer_parameters('True', '~/bags')
    assert p['record'] is True
    assert re.fullmatch(r'.+/bags/rosbag2_\d{4}_\d\d_\d\d-\d\d_\d\d_\d\d', p['bag_path'])
    assert not p['bag_path'].startswith('~')
    with pytest.raises(ValueError, match="record = 'maybe' refused: must be true or false"):
        analyzer_parameters('maybe', '')
