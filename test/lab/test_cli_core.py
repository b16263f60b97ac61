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

"""The df and design command-line contract."""
from __future__ import annotations

import json

from cglp_ros.cli import main
import numpy as np
import pytest


def run_json(capsys, *argv):
    assert main(list(argv)) == 0
    return json.loads(capsys.readouterr().out)


def test_df_json_matches_the_clegg_integrator(capsys):
    rows = run_json(capsys, 'df', 'ci', '--freq-hz', '1', '10', '--harmonics', '1', '3', '--json')
    assert [(r['freq_hz'], r['harmonic']) for r in rows] == [(1, 1), (10, 1), (1, 3), (10, 3)]
    for r in rows:
        w = 2 * np.pi * r['freq_hz']
        expected = np.sqrt(1 + 16 / np.pi ** 2) / w if r['harmonic'] == 1 else 4 / (3 * np.pi * w)
        # the DF of a one-state system is a few dozen complex operations: 64 eps
        # (measured 1); in dB that is 8.7 dB per unit relative error, plus log10's
        # own rounding: 1e3 eps. A wrong harmonic or a 0.1 % gain error fails.
        eps = np.finfo(float).eps
        assert r['gain'] == pytest.approx(expected, rel=64 * eps)
        assert r['gain_db'] == pytest.approx(20 * np.log10(expected), abs=1e3 * eps)
    assert rows[0]['phase_deg'] == pytest.approx(-38.15, abs=0.01)


def test_df_plot_writes_png(tmp_path, capsys):
    out = tmp_path / 'bode.png'
    assert main(['df', 'cglp-gsore', '--gamma', '0.2', '--freq-hz', '100', '--harmonics', '1',
                 '3', '5', '--plot', str(out)]) == 0
    assert out.read_bytes()[:8] == b'\x89PNG\r\n\x1a\n'


@pytest.mark.parametrize('argv,flag', [
    (['df', 'gfore', '--gamma', '1.5', '--freq-hz', '10'], '--gamma'),
    (['df', 'cglp-gfore', '--wf-hz', '50', '--freq-hz', '10'], '--wf-hz'),
    (['df', 'gfore', '--freq-hz', '0'], '--freq-hz'),
    (['df', 'gfore', '--freq-hz', '-3'], '--freq-hz'),
    (['df', 'gfore', '--wr-hz', '0', '--freq-hz', '3'], '--wr-hz'),
    (['df', 'bogus', '--freq-hz', '10'], 'ELEMENT'),
    (['design', 'cglp-gfore', '--gamma', '-1.5'], '--gamma'),
    (['design', 'ri', '--gamma=-1'], '--gamma'),           # DF undefined: was 'Singular matrix'
    (['design', 'bogus'], 'ELEMENT'),
    (['design', 'cglp-gfore', '--gamma', '0', '--wc-hz', '0'], '--wc-hz'),
    (['design', 'cglp-gfore', '--gamma', '0', '--wf-ratio', '0.5'], '--wf-ratio'),
])
def test_bad_arguments_exit_2_with_one_line_naming_the_argument(argv, flag, capsys):
    with pytest.raises(SystemExit) as exc:
        status = main(argv)
        raise SystemExit(status)
    assert exc.value.code == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and flag in err, err


def test_design_json_contract(capsys):
    out = run_json(capsys, 'design', 'cglp-gfore', '--gamma', '0.4', '--json')
    assert set(out) == {'element', 'gamma', 'beta', 'alpha', 'phase_lead_deg', 'scale_a', 'kp',
                        'wc_hz', 'pm_deg', 'target_pm_deg', 'g_pre_db', 'scale_rule'}
    ref = run_json(capsys, 'design', 'linear', '--json')
    assert ref['scale_a'] == pytest.approx(2.9)
    assert out['pm_deg'] == pytest.approx(ref['pm_deg'], abs=1e-6)
    assert out['wc_hz'] == pytest.approx(100.0)
    assert out['scale_a'] < ref['scale_a']


def test_design_pm_deg_and_bandwidth_goal(capsys):
    ref = run_json(capsys, 'design', 'linear', '--pm-deg', '35', '--json')
    assert ref['pm_deg'] == pytest.approx(35.0, abs=1e-6)
    bw = run_json(capsys, 'design', 'ri', '--gamma', '0.5', '--goal', 'bandwidth', '--pm-deg',
                  '35', '--json')
    assert bw['g_pre_db'] == pytest.approx(ref['g_pre_db'], abs=1e-6)
    assert bw['wc_hz'] > 100.0


def test_design_sweep_lists_eighteen_designs(capsys):
    designs = run_json(capsys, 'design', '--sweep', '--json')
    assert len(designs) == 18
    assert {d['element'] for d in designs} == {'ri', 'cglp-gfore', 'cglp-gsore'}
    assert sorted({d['gamma'] for d in designs}) == [0.0, 0.2, 0.4, 0.6, 0.8, 1.0]
    assert main(['design', '--sweep']) == 0
    table = capsys.readouterr().out
    assert 'reference: linear PID' in table and table.count('cglp-gsore') == 6


def test_stability_verdicts_through_the_cli(capsys):
    from cglp_core.design import design_same_bandwidth
    from cglp_core.model.plant import stage_model
    import control
    out = run_json(capsys, 'stability', 'cglp-gfore', '--gamma', '0.4', '--json')
    assert out['verdict'] == 'certified'
    assert out['design']['gamma'] == 0.4
    out = run_json(capsys, 'stability', 'ri', '--gamma', '0', '--json')
    assert out['verdict'] == 'base_unstable'
    # Independent check: the base linear loop of that design has a RHP pole pair: the
    # roots of 1 + L = 0 (control.feedback(L) would build a memoryless StateSpace for
    # its unity path, which NumPy 2.5 deprecates)
    d = design_same_bandwidth('ri', 0.0)
    loop = control.tf(d.controller.base() * stage_model())
    characteristic = np.polyadd(loop.den[0][0], loop.num[0][0])
    assert max(np.real(np.roots(characteristic))) > 0
    assert main(['stability', 'cglp-gsore', '--gamma', '0.4']) == 0
    assert 'only sufficient' in capsys.readouterr().out


@pytest.mark.parametrize('command', [
    ['df', 'ci', '--freq-hz', '10'],
    ['simulate', 'ri', '--gamma', '0.5', '--test', 'tracking'],
    ['frf', 'ci'],
    ['trajectory'],
    ['analyze', 'bag'],
    ['predict', 'ri', '--gamma', '0.5', '--freq-hz', '10'],    # made missing/ and wrote there
])
@pytest.mark.parametrize('where, why', [
    ('missing/x.png', 'does not exist'),
    ('.', 'is a directory'),
    ('x.nosuchformat', 'cannot write'),
])
def test_a_bad_plot_path_is_refused_before_any_work(tmp_path, monkeypatch, capsys, command,
                                                    where, why):
    monkeypatch.chdir(tmp_path)
    with pytest.raises(SystemExit) as exc:
        main([*command, '--plot', where])
    assert exc.value.code == 2
    err = capsys.readouterr().err.strip()
    assert err.splitlines() == [err] and '--plot' in err and why in err, err


def test_plot_writes_exactly_the_path_given_and_says_so(tmp_path, capsys):
    assert main(['df', 'ci', '--freq-hz', '10', '--plot', str(tmp_path / 'bode')]) == 0
    assert (tmp_path / 'bode.png').read_bytes()[:4] == b'\x89PNG'    # no suffix: .png added
    assert f'plot: {tmp_path / "bode.png"}' in capsys.readouterr().out
    assert main(['df', 'ci', '--freq-hz', '10', '--plot', str(tmp_path / 'bode.pdf')]) == 0
    assert (tmp_path / 'bode.pdf').read_bytes()[:4] == b'%PDF'        # the suffix given
    assert not (tmp_path / 'bode.pdf.png').exists()


def test_df_json_has_no_infinity_for_a_zero_harmonic(capsys):
    rows = run_json(capsys, 'df', 'ci', '--freq-hz', '10', '--harmonics', '2', '--json')
    assert rows[0]['gain'] == 0.0 and rows[0]['gain_db'] is None      # even HOSIDF of a CI


@pytest.mark.parametrize('argv, flag', [
    (['design', 'linear', '--gamma', '0.5'], '--gamma'),
    (['design', 'ri', '--gamma', '0.5', '--beta', '2'], '--beta'),
    (['design', 'ri', '--gamma', '0.5', '--wr-ratio', '2'], '--wr-ratio'),
    (['simulate', 'linear', '--gamma', '0.5', '--test', 'tracking'], '--gamma'),
    (['design', '--sweep', '--gamma', '0.2'], '--gamma'),
    # found by scripts/adversarial_cli.py: these were silently ignored (exit 0)
    (['design', 'ri', '--gamma', '0.5', '--wf-ratio', '20'], '--wf-ratio'),
    (['design', 'ri', '--gamma', '0.5', '--min-coherence', '0.5'], '--min-coherence'),
    (['df', 'ci', '--freq-hz', '10', '--beta', '2'], '--beta'),
    (['df', 'gfore', '--freq-hz', '10', '--wf-hz', '500'], '--wf-hz'),
    (['frf', 'ci', '--beta', '2'], '--beta'),
    (['frf', 'ci', '--duration', '5'], '--duration'),
    (['frf', 'ci', '--seed', '5'], '--seed'),
    (['simulate', 'ri', '--gamma', '0.5', '--test', 'tracking', '--seed', '3'], '--seed'),
    (['simulate', 'ri', '--gamma', '0.5', '--test', 'tracking', '--noise-um', '3'],
     '--noise-um'),
    (['simulate', 'linear', '--test', 'tracking', '--reset-band', '1e-6'], '--reset-band'),
    (['predict', 'ri', '--gamma', '0.5', '--freq-hz', '10', '--reset-band', '1e-6'],
     '--reset-band'),
    (['identify', '--seed', '3'], '--seed'),
    (['tune', 'ri', '--beta-range', '0.5', '1'], '--beta-range'),
    (['tune', 'ri', '--wr-range', '0.5', '1'], '--wr-range'),
    (['experiment', '--from', '.', '--duration', '5'], '--duration'),
    (['experiment', '--from', '.', '--stage', 'nominal'], '--stage'),
])
def test_a_flag_that_does_not_apply_is_refused(argv, flag, capsys):
    assert main(argv) == 2
    err = capsys.readouterr().err.strip()
    assert err.splitlines() == [err] and f'{flag} does not apply' in err, err


def test_a_flag_given_its_default_value_is_still_refused_where_it_does_not_apply(capsys):
    # --beta 1 equals the default, but the user wrote it: it is not silently ignored
    assert main(['design', 'cglp-gfore', '--gamma', '0.5', '--beta', '1']) == 2
    assert main(['design', 'cglp-gsore', '--gamma', '0.5', '--beta', '1', '--json']) == 0


def test_a_plot_where_the_file_system_refuses_is_refused_before_any_work(capsys):
    # os.access says yes to root on /proc; only trying to create the file tells
    with pytest.raises(SystemExit) as exc:
        main(['df', 'ci', '--freq-hz', '10', '--plot', '/proc/cglp-no-such-plot.png'])
    assert exc.value.code == 2
    err = capsys.readouterr().err.strip()
    assert err.splitlines() == [err] and '--plot' in err and 'not writable' in err, err


def test_a_fifo_as_plot_path_is_refused_instead_of_blocking(tmp_path, capsys):
    import os
    os.mkfifo(tmp_path / 'fifo.png')
    with pytest.raises(SystemExit) as exc:
        main(['df', 'ci', '--freq-hz', '10', '--plot', str(tmp_path / 'fifo.png')])
    assert exc.value.code == 2
    assert 'not a regular file' in capsys.readouterr().err


@pytest.mark.parametrize('command', [['experiment'], ['tune', 'ri'], ['study-reset']])
@pytest.mark.parametrize('where, why', [
    ('afile', 'is not a directory'),
    ('afile/sub', 'is not a directory'),
    ('/proc/cglp-no-such-dir', 'not writable'),
])
def test_a_bad_output_directory_is_refused_before_any_work(tmp_path, monkeypatch, capsys,
                                                           command, where, why):
    monkeypatch.chdir(tmp_path)
    (tmp_path / 'afile').write_text('x')
    with pytest.raises(SystemExit) as exc:
        main([*command, '--out', where])
    assert exc.value.code == 2
    err = capsys.readouterr().err.strip()
    assert err.splitlines() == [err] and '--out' in err and why in err, err


@pytest.mark.parametrize('flag', ['--out', '--plot'])
def test_identify_into_a_missing_directory_is_refused_before_the_run(tmp_path, capsys, flag):
    # --plot ran the identification, then raised on savefig; --out made the directory
    with pytest.raises(SystemExit) as exc:
        main(['identify', flag, str(tmp_path / 'missing' / 'frf.csv')])
    assert exc.value.code == 2
    err = capsys.readouterr().err.strip()
    assert err.splitlines() == [err] and flag in err and 'does not exist' in err, err


def test_a_bag_cut_by_ctrl_c_analyses_as_partial(tmp_path, capsys):
    from cglp_ros.bag import write_signal_bag
    from cglp_ros.lab.experiment import mark_interrupted
    from cglp_ros.wire import topics as T
    k = np.arange(100)
    bag = tmp_path / 'run'
    write_signal_bag(bag / 'split_0000', {T.ERROR: (k * 100_000, 1e-9 * np.sin(k))})
    whole = run_json(capsys, 'analyze', str(bag), '--json')['bags'][0]
    assert whole['complete'], whole['notes']
    mark_interrupted(bag, 'ri_g0.5_tracking was stopped by SIGINT')   # as run_plan does
    for path in (bag, bag / 'split_0000'):
        cut = run_json(capsys, 'analyze', str(path), '--json')['bags'][0]
        assert not cut['complete'] and cut['samples'] == 100
        assert any('interrupted' in note and 'SIGINT' in note for note in cut['notes'])
    # the library sees it too (the experiment's --from and user code call analyze_bag)
    from cglp_ros.bag import analyze_bag
    assert not analyze_bag(bag).complete


@pytest.fixture
def design_file(tmp_path):
    from cglp_core.design import design_same_bandwidth
    from cglp_core.design_file import save_design_file
    return save_design_file(design_same_bandwidth('cglp-gsore', 0.4), tmp_path / 'd.json')


def test_design_flags_beside_a_design_file_are_refused(design_file, capsys):
    assert main(['design', '--design-file', str(design_file), '--json']) == 0
    capsys.readouterr()
    assert main(['design', '--design-file', str(design_file), '--wc-hz', '200']) == 2
    err = capsys.readouterr().err.strip()
    assert err.splitlines() == [err] and '--wc-hz does not apply with --design-file' in err


@pytest.mark.parametrize('flag', ['--design-file', '--plant-frf'])
@pytest.mark.parametrize('kind', ['fifo', 'binary'])
def test_a_fifo_or_binary_design_or_frf_file_is_one_line(tmp_path, capsys, flag, kind):
    import os
    path = tmp_path / 'input'
    if kind == 'fifo':
        os.mkfifo(path)             # was: the read blocked for ever
    else:
        path.write_bytes(bytes(range(256)) * 4)     # was: UnicodeDecodeError
    argv = ['design', '--json', flag, str(path)]
    if flag == '--plant-frf':
        argv[1:1] = ['ri', '--gamma', '0.5']
    assert main(argv) == 2
    err = capsys.readouterr().err.strip()
    assert err.splitlines() == [err] and str(path) in err, err


def test_a_design_file_whose_numbers_overflow_is_one_line(design_file, capsys):
    import json
    data = json.loads(design_file.read_text())
    data['design']['wc'] = 1e300                    # was: OverflowError in gsore
    design_file.write_text(json.dumps(data))
    assert main(['design', '--design-file', str(design_file)]) == 2
    err = capsys.readouterr().err.strip()
    assert err.splitlines() == [err] and str(design_file) in err and 'wc' in err, err


def test_no_command_says_so_on_stderr(capsys):
    assert main([]) == 2
    err = capsys.readouterr().err.strip()
    assert err.splitlines() == [err] and 'COMMAND' in err
