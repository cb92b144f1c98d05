"""
End to end: the installed ``maglev analyze`` console script, run as a subprocess.

Wall time: about 20 s on a shared 2-core machine (30 Python processes; figures about 3 s).
"""

from __future__ import annotations

import json
import os
import re
import subprocess

from maglev_ros.model import physics as ph
from maglev_ros.model import sampled as sp
import pytest

P0 = ph.MaglevParams()


def run(cmd, *args, check=True, timeout=120):
    proc = subprocess.run(
        [*cmd, 'analyze', *args],
        capture_output=True,
        text=True,
        timeout=timeout,
        env={**os.environ, 'OPENBLAS_NUM_THREADS': '1'},
    )
    if check:
        assert proc.returncode == 0, proc.stderr
    return proc


def critical_json(cmd, *args):
    proc = run(cmd, 'critical', '--json', *args)
    return json.loads(
        proc.stdout, parse_constant=lambda c: pytest.fail(f'non-JSON constant {c} in output')
    )


def test_help(maglev_cmd):
    out = run(maglev_cmd, '--help').stdout
    for word in ('tables', 'critical', 'figures', 'log'):
        assert word in out
    out = run(maglev_cmd, 'critical', '--help').stdout
    for word in (
        '--config',
        '--scenario',
        '--set',
        '--json',
        'lift_coefficient',
        'control_delay_steps',
    ):
        assert word in out


def test_tables(maglev_cmd):
    out = run(maglev_cmd, 'tables').stdout
    assert 'Table 2' in out and 'Table 3' in out and 'km/h' in out
    # closed form and eigenvalue scan, to 2 decimals, next to the study's value
    for closed, printed in (
        ('1278.16', '1278.2'),
        ('721.67', '721.7'),
        ('1820.96', '1821.0'),
        ('720.61', '720.6'),
        ('3264.44', '3264.4'),
        ('1309.91', '1309.9'),
    ):
        assert re.search(rf'{closed}\s+{closed}\s+[AB]\s+{printed}', out), closed
    m = re.search(r'max \|closed form - study\|: A ([\d.]+) km/h, B ([\d.]+) km/h', out)
    assert m and float(m.group(1)) <= 0.05 and float(m.group(2)) <= 0.05
    # docs/model.md section 7 table
    for rate, d, va in (
        ('1000', '0', '668.7'),
        ('1000', '1', '548.1'),
        ('1000', '2', '395.0'),
        ('2000', '0', '695.6'),
        ('10000', '0', '716.5'),
        ('200', '0', '397.5'),
    ):
        assert re.search(rf'^\s*{rate}\s+{d}\s+{va}\s', out, re.M), (rate, d)
    assert re.search(r'^\s*100\s+0\s+unstable at rest', out, re.M)
    assert 'misprint' in out


def test_critical_json_defaults_match_core(maglev_cmd):
    r = critical_json(maglev_cmd)
    assert r['critical_speed_A_kmh'] == pytest.approx(
        float(ph.critical_speed_A(P0)[0]) * 3.6, abs=1e-6
    )
    assert r['critical_speed_A_kmh'] == pytest.approx(721.7, abs=0.05)
    assert r['critical_speed_B_kmh'] is None
    assert r['first_instability']['kind'] == 'A'
    assert r['first_instability']['speed_kmh'] == pytest.approx(721.665, abs=0.01)
    assert (r['control_rate'], r['control_delay_steps']) == (1000.0, 0)
    assert r['sampled_critical_speed_A_kmh'] == pytest.approx(668.7, abs=0.5)
    assert r['sampled_critical_speed_B_kmh'] is None
    assert r['sampled_first_instability'] == {
        'kind': 'A',
        'speed_kmh': pytest.approx(668.66, abs=0.01),
    }
    op = r['operating_point_at_rest']
    assert op['current_A'] == pytest.approx(17.88, abs=0.005) and op['voltage_V'] == pytest.approx(
        178.8, abs=0.05
    )
    eig = [complex(*z) for z in r['eigenvalues_at_rest']]
    assert eig == pytest.approx([-0.272 + 6.329j, -0.272 - 6.329j, -4.490], abs=1e-3)
    assert r['parameters']['kp'] == 20000.0 and r['parameters']['lift_coefficient'] == -0.03


@pytest.mark.parametrize(
    'sets, key, expected',
    [
        (['control_rate=1000'], 'sampled_critical_speed_A_kmh', 668.7),
        (['control_delay_steps=1'], 'sampled_critical_speed_A_kmh', 548.1),
        (['control_rate=200'], 'sampled_critical_speed_A_kmh', 397.5),
        (['ka=60', 'lift_coefficient=-0.06'], 'critical_speed_A_kmh', 720.6),
        (['lift_coefficient=0.03'], 'critical_speed_B_kmh', 1868.4),
        (
            ['lift_coefficient=0.03', 'control_delay_steps=2'],
            'sampled_critical_speed_B_kmh',
            1868.4,
        ),
    ],
)
def test_critical_set(maglev_cmd, sets, key, expected):
    args = [a for s in sets for a in ('--set', s)]
    assert critical_json(maglev_cmd, *args)[key] == pytest.approx(
        expected, abs=0.5 if 'sampled' in key else 0.05
    )


def test_critical_null_cases(maglev_cmd):
    r = critical_json(maglev_cmd, '--set', 'lift_coefficient=0')
    assert r['critical_speed_A_kmh'] is None and r['critical_speed_B_kmh'] is None
    assert r['first_instability'] == {'kind': None, 'speed_kmh': None}
    assert r['max_holdable_speed_kmh'] is None
    r = critical_json(maglev_cmd, '--set', 'lift_coefficient=0.03')
    assert r['critical_speed_A_kmh'] is None and r['first_instability']['kind'] == 'B'
    # the magnet cannot be held at rest: kind 'hold' at 0, no eigenvalues, no NaN anywhere
    r = critical_json(maglev_cmd, '--set', 'mass=1')
    assert r['first_instability'] == {'kind': 'hold', 'speed_kmh': 0.0}
    assert r['operating_point_at_rest']['exists'] is False and r['eigenvalues_at_rest'] is None


def test_critical_config_and_scenario_files(maglev_cmd, tmp_path):
    (tmp_path / 'c.yaml').write_text('/**:\n  ros__parameters:\n    ka: 60.0\n')
    (tmp_path / 's.yaml').write_text('/**:\n  ros__parameters:\n    lift_coefficient: -0.01\n')
    r = critical_json(
        maglev_cmd, '--config', str(tmp_path / 'c.yaml'), '--scenario', str(tmp_path / 's.yaml')
    )
    assert r['critical_speed_A_kmh'] == pytest.approx(1821.0, abs=0.05)


def test_critical_text(maglev_cmd):
    out = run(maglev_cmd, 'critical', '--set', 'control_delay_steps=1').stdout
    assert (
        '721.67 km/h' in out
        and '548.14 km/h' in out
        and 'never reached' in out
        and 'I0 = 17.884 A' in out
    )
    out = run(maglev_cmd, 'critical', '--set', 'mass=1').stdout
    assert 'cannot be held' in out and 'no equilibrium' in out


@pytest.mark.parametrize(
    'args, words',
    [
        (['critical', '--set', 'kpp=1'], ["unknown parameter 'kpp'"]),
        (['critical', '--set', 'kp=abc'], ["'kp'", "'abc'", 'a number']),
        (['critical', '--set', 'mass=0'], ["'mass'", "'0'", '> 0']),
        (['critical', '--set', 'nominal_gap=-1'], ["'nominal_gap'", '> 0']),
        (['critical', '--set', 'turns=0'], ["'turns'", '>= 1']),
        (
            ['critical', '--set', 'control_delay_steps=0.5'],
            ["'control_delay_steps'", 'an integer'],
        ),
        (['critical', '--set', 'kp'], ['NAME=VALUE']),
        (['critical', '--config', '/nonexistent/p.yaml'], ['not found']),
        (['critical', '--scenario', 'no_such_scenario'], ['not found']),
        (['critical', '--bogus'], ['unrecognized arguments']),
        (['frobnicate'], ['invalid choice']),
        (['critical', '--max-speed', '-5'], ['--max-speed']),
        ([], ['required']),
    ],
)
def test_bad_input_one_line_exit_2(maglev_cmd, args, words):
    proc = run(maglev_cmd, *args, check=False)
    assert proc.returncode == 2
    assert 'Traceback' not in proc.stderr
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1, proc.stderr
    for w in words:
        assert w in lines[0]
    assert proc.stdout == ''


def test_malformed_yaml_one_line(maglev_cmd, tmp_path):
    bad = tmp_path / 'bad.yaml'
    bad.write_text('/**:\n  ros__parameters:\n    kp: [1, 2\n')
    proc = run(maglev_cmd, 'critical', '--config', str(bad), check=False)
    assert proc.returncode == 2 and 'Traceback' not in proc.stderr
    assert len(proc.stderr.strip().splitlines()) == 1 and 'not valid YAML' in proc.stderr


def test_log_is_dispatched(maglev_cmd, tmp_path):
    """`maglev analyze log` reaches the offline monitor: a missing log is a one-line user error."""
    proc = run(maglev_cmd, 'log', str(tmp_path / 'missing.mcap'), check=False)
    assert proc.returncode == 2 and 'Traceback' not in proc.stderr
    assert len(proc.stderr.strip().splitlines()) == 1 and 'missing.mcap' in proc.stderr


def test_figures(maglev_cmd, tmp_path):
    out = tmp_path / 'figs'
    proc = run(maglev_cmd, 'figures', '--out', str(out))
    listed = proc.stdout.split()
    pngs = sorted(out.glob('*.png'))
    assert len(pngs) == 13 and sorted(map(str, pngs)) == sorted(listed)
    for i in range(2, 15):
        assert len([p for p in pngs if p.name.startswith(f'fig{i:02d}_')]) == 1
    for p in pngs:
        data = p.read_bytes()
        assert data[:8] == b'\x89PNG\r\n\x1a\n' and len(data) > 10_000, p.name


def test_figures_refuses_a_file(maglev_cmd, tmp_path):
    target = tmp_path / 'file'
    target.write_text('x')
    proc = run(maglev_cmd, 'figures', '--out', str(target), check=False)
    assert (
        proc.returncode == 2
        and 'not a directory' in proc.stderr
        and 'Traceback' not in proc.stderr
    )
    assert target.read_text() == 'x'


def test_sampled_json_consistent_with_core(maglev_cmd):
    r = critical_json(maglev_cmd, '--set', 'control_rate=2000', '--set', 'control_delay_steps=1')
    core = sp.sampled_critical_speeds(P0, 2000.0, 1)
    assert r['sampled_critical_speed_A_kmh'] == pytest.approx(core.A.speed_kmh, abs=1e-6)
    assert len(r['sampled_multipliers_at_rest']) == 4
    assert all(abs(complex(*z)) < 1 for z in r['sampled_multipliers_at_rest'])
