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
