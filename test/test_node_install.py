"""colcon build of a clean copy: executables where ``ros2 run`` looks, and they start."""

import os
from pathlib import Path
import shutil
import signal
import subprocess
import sys

from diagnostic_msgs.msg import DiagnosticArray
import pytest
from ros_harness import child_env, Probe

ROOT = Path(__file__).resolve().parents[1]
COLCON = Path(sys.executable).with_name('colcon')
#: executable → a topic it publishes once up (its presence on the graph)
LOOP_EXECUTABLES = {'sim_node': '/joint_states', 'controller_node': '/joint_commands',
                    'setpoint_node': '/setpoint'}


@pytest.fixture(scope='module')
def install(tmp_path_factory):
    if not COLCON.exists():
        pytest.skip(f'colcon not installed next to {sys.executable}')
    tmp = tmp_path_factory.mktemp('colcon')
    src = tmp / 'src' / 'swg_actuator'
    # A copy, so the build never writes into the work tree.
    shutil.copytree(ROOT, src, ignore=shutil.ignore_patterns(
        '.venv', 'build', 'install', 'log', '.git', '__pycache__', '*.egg-info',
        'swg_bags', '.pytest_cache'))
    res = subprocess.run([str(COLCON), 'build', '--base-paths', str(src),
                          '--build-base', str(tmp / 'build'),
                          '--install-base', str(tmp / 'install')],
                         cwd=tmp, capture_output=True, text=True, timeout=300)
    assert res.returncode == 0, res.stdout[-3000:] + res.stderr[-3000:]
    return tmp / 'install'


def test_layout_of_the_install(install):
    pkg = install / 'swg_actuator'
    assert (pkg / 'share' / 'ament_index' / 'resource_index' / 'packages'
            / 'swg_actuator').is_file()
    assert (pkg / 'share' / 'swg_actuator' / 'package.xml').is_file()
    for exe in LOOP_EXECUTABLES:
        path = pkg / 'lib' / 'swg_actuator' / exe
        assert path.is_file() and os.access(path, os.X_OK), path


@pytest.fixture(scope='module')
def probe():
    p = Probe('test_install_probe')
    yield p
    p.close()


@pytest.mark.parametrize('exe', sorted(LOOP_EXECUTABLES))
def test_installed_executable_starts_and_stops(install, probe, exe, tmp_path):
    pkg = install / 'swg_actuator'
    site = next(pkg.glob('lib/python3*/site-packages'))
    env = child_env()
    env['PYTHONPATH'] = str(site)     # what `source install/setup.bash` provides
    log = open(tmp_path / f'{exe}.log', 'w')
    proc = subprocess.Popen([str(pkg / 'lib' / 'swg_actuator' / exe)], env=env, cwd=tmp_path,
                            stdout=log, stderr=subprocess.STDOUT)
    diags = probe.collect(DiagnosticArray, '/diagnostics', lambda m: [
        st.name for st in m.status])
    try:
        topic = LOOP_EXECUTABLES[exe]
        probe.spin_until(lambda: probe.node.count_publishers(topic) >= 1 or
                         proc.poll() is not None, 30.0, f'{exe} on the graph')
        # Its diagnostics come from the spinning executor: the node is fully up.
        probe.spin_until(lambda: any(n.startswith(exe) for names in diags for n in names)
                         or proc.poll() is not None, 30.0, f'{exe} diagnostics')
        assert proc.poll() is None, (tmp_path / f'{exe}.log').read_text()
        proc.send_signal(signal.SIGINT)
        assert proc.wait(10.0) == 0, (tmp_path / f'{exe}.log').read_text()
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
        log.close()
        probe.drop_subscriptions()
