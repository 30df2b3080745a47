"""The ``sweep`` command: tables, files, plots, parallel = serial, one-line errors (exit 2)."""

import csv
import os
import subprocess
import sys

import pytest

from swg_actuator.cli.sweep import main

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def _rows(path):
    with open(path) as fh:
        return list(csv.DictReader(fh))


def test_step_sweep_writes_table_csv_markdown_and_plots(tmp_path, capsys):
    out = tmp_path / 'bl'
    rc = main(['--vary', 'gear.backlash=0x,1x,2x', '--test', 'step', '--amplitude', '0.01',
               '--load', '10', '--workers', '1', '--no-progress', '--out', str(out)])
    assert rc == 0
    text = capsys.readouterr().out
    assert 'static_error' in text and 'load 10 N·m' in text
    rows = _rows(out / 'sweep.csv')
    assert len(rows) == 3
    err = [float(r['static_error (rad)']) for r in rows]
    assert err[0] < err[1] < err[2]
    assert (out / 'sweep.md').read_text().count('\n|') >= 4
    for png in ('static_error_vs_gear_backlash.png', 'responses.png'):
        assert (out / png).stat().st_size > 5000


def test_sine_sweep_with_bode_plot(tmp_path, capsys):
    out = tmp_path / 'd'
    rc = main(['--vary', 'damping=1x,5x', '--bode', '--bode-frequencies', '1,10',
               '--workers', '1', '--no-progress', '--out', str(out)])
    assert rc == 0
    text = capsys.readouterr().out
    assert text.count('# Bode') == 2
    lags = [float(r['phase_lag_deg (deg)']) for r in _rows(out / 'sweep.csv')]
    assert lags[1] > lags[0] + 10.0
    assert (out / 'bode.png').stat().st_size > 5000
    assert (out / 'phase_lag_deg_vs_damping.png').exists()


@pytest.mark.parametrize('argv, fragment', [
    (['--vary', 'gear.backlash=1'], 'gear.backlash = 1.0 refused'),
    (['--vary', 'gear.nope=1'], 'unknown parameter'),
    (['--vary', 'gear.backlash'], 'NAME=VALUES'),
    (['--test', 'square'], 'invalid choice'),
    (['--frequency', '-1'], 'frequency'),
    (['--controller', 'velocity.kp=-5'], 'velocity.kp'),
    (['--set', 'lubricant=olive_oil'], 'lubricant'),
    (['--bode', '--bode-frequencies', '5:1:3'], 'bode-frequencies'),
    (['--workers', '0'], 'workers'),
    (['--article', '--vary', 'damping=1'], 'no --vary'),
])
def test_bad_input_gives_one_line_and_exit_2(argv, fragment, capsys):
    assert main(argv + ['--no-progress']) == 2
    err = capsys.readouterr().err
    assert err.count('\n') == 1 and err.startswith('sweep: error:')
    assert fragment in err


def test_module_entry_point_parallel_equals_serial():
    args = [sys.executable, '-m', 'swg_actuator.cli.sweep', '--vary',
            'lubricant=grease_a,grease_b', '--vary', 'temperature=-40,20', '--no-progress']
    env = dict(os.environ, PYTHONPATH=ROOT)
    par = subprocess.run(args + ['--workers', '2'], capture_output=True, text=True,
                         timeout=120, cwd=ROOT, env=env)
    ser = subprocess.run(args + ['--workers', '1'], capture_output=True, text=True,
                         timeout=120, cwd=ROOT, env=env)
    assert par.returncode == 0 and ser.returncode == 0, par.stderr + ser.stderr
    assert 'on 2 worker(s)' in par.stderr
    assert par.stdout == ser.stdout  # each run is a pure function of (parameters, test)


def test_module_entry_point_bad_input_exit_2():
    r = subprocess.run([sys.executable, '-m', 'swg_actuator.cli.sweep', '--vary',
                        'temperature=-100'], capture_output=True, text=True, timeout=60,
                       cwd=ROOT, env=dict(os.environ, PYTHONPATH=ROOT))
    assert r.returncode == 2
    assert r.stderr.strip().count('\n') == 0 and 'temperature' in r.stderr


def test_article_subcommand_writes_tables_and_figures(tmp_path):
    out = tmp_path / 'article'
    assert main(['article', '--workers', '1', '--no-progress', '--out', str(out)]) == 0
    md = (out / 'article_tables.md').read_text()
    for title in ('Table 1', 'Table 2', 'Table 3', 'Stiffness'):
        assert title in md
    for png in ('phase_lag_vs_damping.png', 'step_vs_damping.png', 'bode_stiffness.png',
                'limit_cycle_vs_backlash.png', 'phase_lag_vs_temperature.png'):
        assert (out / png).stat().st_size > 5000
    assert (out / 'grease_sine.csv').exists()
