# Copyright 2026 cglp developers
#
# Licensed under the Apache License, Version 2.0 (the "License");
# you may not use this file except in compliance with the License.
# You may obtain a copy of the License at
#
#     http://www.apache.org/licenses/LICENSE-2.0
#
# Unless required by applicable law or agreed to in writing, software
# distributed under the License is distributed on an "AS IS" BASIS,
# WITHOUT WARRANTIES OR CONDITIONS OF ANY KIND, either express or implied.
# See the License for the specific language governing permissions and
# limitations under the License.

"""``cglp trajectory`` through cglp_ros.cli.main."""
from __future__ import annotations

import json

from cglp_core.sim.trajectory import make4, triangle
from cglp_ros.cli import main
import pytest


def _json(capsys, argv):
    assert main(argv) == 0
    return json.loads(capsys.readouterr().out)


def test_single_move_json_matches_closed_form(capsys):
    out = _json(capsys, ['trajectory', '--json'])
    assert set(out) == {'t', 'snap', 'duration'}
    # default bounds: t1 = j/d, t2 = a/(d t1) - t1, t3 = v/a - (2 t1 + t2), t4 = p/v - T4_0
    # a few roundings of quotients and differences of times up to 0.1 s: 16 eps of 0.1 s
    assert out['t'] == pytest.approx([5e-3, 5e-3, 5e-3, 65e-3], abs=4e-16)
    assert out['duration'] == pytest.approx(8 * 5e-3 + 4 * 5e-3 + 2 * 5e-3 + 65e-3)
    assert out['snap'] == pytest.approx(1e-3 / (5e-3 * 10e-3 * 20e-3 * 100e-3))


def test_options_reach_make4(capsys):
    argv = ['trajectory', '--distance=-2e-4', '--v', '0.02', '--a', '1', '--j', '100',
            '--d', '2e4', '--ts', '2e-4', '--json']
    out = _json(capsys, argv)
    tm = make4(-2e-4, 0.02, 1.0, 100.0, 2e4, 2e-4)
    assert out['t'] == pytest.approx(list(tm.t))
    assert out['snap'] == pytest.approx(tm.snap) and out['duration'] == pytest.approx(tm.duration)
    for t in out['t']:
        assert t / 2e-4 == pytest.approx(round(t / 2e-4), abs=1e-9)


def test_continuous_time(capsys):
    out = _json(capsys, ['trajectory', '--ts', '0', '--distance', '3e-4', '--json'])
    tm = make4(3e-4, ts=0.0)
    assert out['snap'] == pytest.approx(1e4)  # continuous time uses the bound exactly
    assert out['duration'] == pytest.approx(tm.duration)


def test_text_output(capsys):
    assert main(['trajectory']) == 0
    text = capsys.readouterr().out
    for key in ('t1', 't2', 't3', 't4', 'snap', 'duration'):
        assert key in text


def test_triangle(capsys):
    out = _json(capsys, ['trajectory', '--triangle', '--json'])
    assert out['period'] == pytest.approx(0.27)
    assert out['peak_position'] == pytest.approx(0.5e-3)
    assert out['peak_velocity'] == pytest.approx(0.01)
    assert out['peak_acceleration'] == pytest.approx(0.5)
    assert out['peak_jerk'] == pytest.approx(50.0)
    assert out['peak_snap'] == pytest.approx(1e4)
    out = _json(capsys, ['trajectory', '--triangle', '--period', '0.4', '--dwell', '0.02',
                         '--periods', '2', '--json'])
    ref = triangle(period=0.4, dwell=0.02, periods=2)
    assert out['period'] == pytest.approx(0.4)
    assert out['peak_velocity'] == pytest.approx(ref.peaks()['velocity'])
    assert main(['trajectory', '--triangle']) == 0
    assert 'period' in capsys.readouterr().out


@pytest.mark.parametrize('argv', [['trajectory', '--plot'],
                                  ['trajectory', '--triangle', '--periods', '2', '--plot']])
def test_plot_writes_png(tmp_path, capsys, argv):
    path = tmp_path / 'traj.png'
    assert main(argv + [str(path)]) == 0
    assert path.read_bytes()[:8] == b'\x89PNG\r\n\x1a\n'


@pytest.mark.parametrize('argv, option', [
    (['--v', '0'], '--v'), (['--a', '-1'], '--a'), (['--j', 'nan'], '--j'), (['--d', '0'], '--d'),
    (['--distance', '0'], '--distance'), (['--ts=-1e-4'], '--ts'),
    (['--period', '0.3'], '--period'), (['--triangle', '--period', '0.01'], '--period'),
    (['--triangle', '--ts', '0'], '--ts'), (['--triangle', '--dwell', '-1'], '--dwell'),
    (['--triangle', '--periods', '0'], '--periods'),
    (['--triangle', '--period', '0.4', '--v', '0.01'], '--period and --v'),  # named no flag before
])
def test_bad_input_exits_2_naming_the_option(capsys, argv, option):
    try:
        status = main(['trajectory'] + argv)
    except SystemExit as exc:           # refused while parsing (a range the flag declares)
        status = exc.code
    assert status == 2
    err = capsys.readouterr().err
    assert err.startswith('cglp trajectory: error:') and option in err
    assert len(err.strip().splitlines()) == 1


def test_unparsable_number_is_an_argparse_error(capsys):
    with pytest.raises(SystemExit) as exc:
        main(['trajectory', '--v', 'fast'])
    assert exc.value.code == 2
    assert '--v' in capsys.readouterr().err


def test_plot_to_unwritable_path(capsys, tmp_path):
    with pytest.raises(SystemExit) as exc:       # refused while parsing, before any work
        main(['trajectory', '--plot', str(tmp_path / 'no' / 'such' / 'dir.png')])
    assert exc.value.code == 2
    assert '--plot' in capsys.readouterr().err
