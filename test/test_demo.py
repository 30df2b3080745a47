"""`make demo`'s job, shortened: the four nodes close the loop, a bag is written, lag printed."""

from pathlib import Path
import re
import subprocess
import sys

import yaml

ROOT = Path(__file__).resolve().parents[1]


def test_demo_runs_the_loop_and_prints_the_phase_lag(tmp_path):
    proc = subprocess.run([sys.executable, '-m', 'swg_actuator.cli.demo', '--duration', '6'],
                          cwd=tmp_path, capture_output=True, text=True, timeout=240)
    out = proc.stdout + proc.stderr
    assert proc.returncode == 0, out
    lag = re.search(r'phase lag \(settled\)\s+([-\d.]+) deg', out)
    tail = re.search(r'phase lag \(last 5 per.\)\s+([-\d.]+) deg', out)
    online = re.search(r'analyzer phase lag\s+([-\d.]+) deg over ([\d.]+)-([\d.]+) s', out)
    same = re.search(r'the bag, that window\s+([-\d.]+) deg \((same|the bag holds)', out)
    bag = re.search(r'^\s+bag\s+(\S+)$', out, re.MULTILINE)
    assert lag and tail and online and same and bag, out
    # The nominal gear at 1 Hz lags about 3.3° (batch core: 3.10° after 2 s of settling).
    assert 1.0 < float(lag.group(1)) < 8.0, out
    assert 1.0 < float(tail.group(1)) < 8.0, out
    # The analyzer's last figure is the bag's over the analyzer's own window (same
    # samples, same fit; each printed to 0.01°), wherever that window lies: on a busy
    # machine the recorder trails by seconds.  A sample the recorder got again after
    # the analysis ran is in the bag only; the demo then says so and the fits may differ.
    # The window is whole periods, at most analyzer_node's window_periods (5).
    if same.group(2) == 'same':
        assert abs(float(same.group(1)) - float(online.group(1))) <= 0.011, out
    else:       # what the analyzer fitted, the recorder wrote: the bag holds no fewer
        n = re.search(r'holds (\d+) setpoint, (\d+) joint_states samples there; '
                      r'the analyzer had (\d+), (\d+)\)', out)
        assert n and int(n.group(1)) >= int(n.group(3)) and int(n.group(2)) >= int(n.group(4)), out
    periods = float(online.group(3)) - float(online.group(2))
    assert 1 <= round(periods) <= 5 and abs(periods - round(periods)) < 0.011, out
    meta = yaml.safe_load((tmp_path / bag.group(1) / 'metadata.yaml').read_text())
    # the demo's topics (DEMO_TOPICS), not every 1 kHz loop topic
    topics = {t['topic_metadata']['name']: t['message_count']
              for t in meta['rosbag2_bagfile_information']['topics_with_message_count']}
    assert {'/joint_states', '/setpoint', '/diagnostics'} <= set(topics) and not \
        {'/gear_torque', '/motor_torque', '/gear_deflection', '/joint_commands'} & set(topics), \
        topics
