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

"""
Bad numbers on the command line: one line naming the flag and exit 2, never a traceback.

The inputs the adversarial pass of issue 13 found, then hypothesis drawing
random values (NaN, infinities, huge, tiny, negative, integers beyond int64)
for every numeric flag of the quick commands.  ``simulate``, ``frf``,
``experiment`` and ``analyze`` run for seconds per input, too slow to fuzz
here; their size limits are checked by the listed inputs.
"""
from __future__ import annotations

import argparse

from cglp_ros.cli import build_parser, main
from hypothesis import given, HealthCheck, settings
from hypothesis import strategies as st
import pytest


def _exit_status(argv) -> int:
    try:
        return main(argv)
    except SystemExit as exc:          # argparse's one-line error
        return exc.code


@pytest.mark.parametrize('argv, flag', [
    (['trajectory', '--triangle', '--periods', '100000000'], '--periods'),
    (['trajectory', '--triangle', '--dwell', '1e9'], '--dwell'),
    (['trajectory', '--triangle', '--period', '1e9'], '--period'),
    (['trajectory', '--triangle', '--ts', '1e-9'], '--ts'),
    (['trajectory', '--ts', '1e300'], '--ts'),
    (['trajectory', '--triangle', '--ts', '1e-6', '--periods', '1000'], '--periods'),
    (['frf', 'ci', '--points', '100000000'], '--points'),
    (['frf', 'ci', '--excitation', 'chirp', '--duration', '1e12'], '--duration'),
    (['design', 'cglp-gsore', '--gamma', '0.5', '--beta', '1e308'], '--beta'),
    (['design', 'cglp-gfore', '--gamma', '0.5', '--wc-hz', '1e9'], '--wc-hz'),
    (['design', 'ri', '--gamma=-1'], '--gamma'),
])
def test_listed_bad_input_is_one_line_naming_the_flag(argv, flag, capsys):
    assert _exit_status(argv) == 2
    err = capsys.readouterr().err.strip()
    assert err.splitlines() == [err] and flag in err, err


def test_size_limits_are_stated(capsys):
    assert _exit_status(['frf', 'ci', '--excitation', 'noise', '--duration', '1e5']) == 2
    assert 'the limit is 2e+07 samples' in capsys.readouterr().err


def _numeric_flags(command: str) -> list[str]:
    from cglp_ros.cli.common import output_dir, output_file, plot_path
    parser = build_parser()
    sub = next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction))
    # output paths take any text (a file called nan.png is fine): not numeric flags, and
    # fuzzing them wrote files such as -1775.png into the working directory
    return sorted(a.option_strings[-1] for a in sub.choices[command]._actions
                  if a.option_strings and a.type is not None and a.choices is None
                  and a.type not in (output_file, output_dir, plot_path))


BASE = {
    'design': ['design', 'cglp-gsore', '--gamma', '0.4'],
    'df': ['df', 'cglp-gsore', '--freq-hz', '100'],
    'trajectory': ['trajectory', '--triangle'],
}

numbers = st.one_of(
    st.floats(allow_nan=True, allow_infinity=True).map(repr),
    st.integers(min_value=-10 ** 20, max_value=10 ** 20).map(str),
    st.sampled_from(['0', '-0.0', '1e-300', '1e300', '5e-324', 'nan', '-inf', '', 'x']))


def test_the_fuzzed_commands_have_numeric_flags():
    assert '--wc-hz' in _numeric_flags('design') and '--harmonics' in _numeric_flags('df')
    assert '--ts' in _numeric_flags('trajectory')


@pytest.mark.parametrize('command', sorted(BASE))
@settings(max_examples=60, deadline=None,
          suppress_health_check=[HealthCheck.too_slow, HealthCheck.function_scoped_fixture])
@given(data=st.data())
def test_random_numbers_exit_0_or_2_never_a_traceback(command, data, capsys):
    flag = data.draw(st.sampled_from(_numeric_flags(command)), label='flag')
    value = data.draw(numbers, label='value')
    argv = [*BASE[command], f'{flag}={value}']
    status = _exit_status(argv)         # any other exception fails the test with its traceback
    captured = capsys.readouterr()
    assert status in (0, 2), (argv, status, captured.err)
    if status == 2:
        assert len(captured.err.strip().splitlines()) == 1, (argv, captured.err)


@pytest.fixture(scope='module')
def small_bag(tmp_path_factory):
    from cglp_ros.bag import write_signal_bag
    from cglp_ros.wire import topics as T
    import numpy as np
    k = np.arange(200)
    stamps, e = k * 100_000, 1e-9 * np.sin(k / 7.0)
    path = tmp_path_factory.mktemp('bag') / 'bag'
    write_signal_bag(path, {T.ERROR: (stamps, e), T.REFERENCE: (stamps, e),
                            T.ENCODER: (stamps, 0 * e)})
    return path


def test_a_diagnostics_topic_given_and_absent_is_noted(small_bag, capsys):
    import json
    assert main(['analyze', str(small_bag), '--diagnostics-topic', '/axis9/diagnostics',
                 '--json']) == 0
    (bag,) = json.loads(capsys.readouterr().out)['bags']
    assert '--diagnostics-topic /axis9/diagnostics: no messages in this bag' in bag['notes']
    assert main(['analyze', str(small_bag), '--json']) == 0      # the default: no note
    (bag,) = json.loads(capsys.readouterr().out)['bags']
    assert not any('diagnostics' in note for note in bag['notes'])


@pytest.mark.parametrize('argv, flag', [
    (['--skip-s', '1e308'], '--skip-s'),            # was OverflowError in metrics
    (['--skip-s=-1'], '--skip-s'),                  # was "skip_s: ..."
    (['--fs-hz', '1e308'], '--fs-hz'),              # was exit 0
    (['--fs-hz', 'inf'], '--fs-hz'),
    # the error topic (a JointState), named as it is in the bag
    (['--diagnostics-topic', 'cglp/error'], '--diagnostics-topic'),
    (['--field', 'position[-1]'], '--field'),
    (['--field', 'position[99999999999999999999]'], '--field'),
])
def test_analyze_errors_name_the_flag_not_the_keyword(small_bag, argv, flag, capsys):
    assert _exit_status(['analyze', str(small_bag), *argv]) == 2
    err = capsys.readouterr().err.strip()
    assert err.splitlines() == [err] and flag in err, err


@pytest.mark.parametrize('argv, flag', [
    (['simulate', 'ri', '--gamma', '0.5', '--test', 'tracking', '--duration', '1e9'],
     '--duration'),                                 # was "duration must lie ..."
    (['simulate', 'ri', '--gamma', '0.5', '--test', 'tracking', '--duration', '3000'],
     '--duration'),                                 # 3e7 samples: over the limit
    (['simulate', 'ri', '--gamma', '0.5', '--test', 'tracking', '--duration', '1e-3'],
     '--duration'),                                 # was "skip_s must lie ..."
    (['simulate', 'ri', '--gamma', '0.5', '--test', 'precision', '--noise-um', '1e308'],
     '--noise-um'),                                 # was "noise_amplitude must lie ..."
    (['simulate', 'ri', '--gamma', '0.5', '--test', 'tracking', '--seed=-1'], '--seed'),
    (['experiment', '--gammas', '0.5', '0.5'], '--gammas'),     # one bag for two runs
    (['experiment', '--gammas', '0.51', '0.54'], '--gammas'),
    (['tune', 'ri', '--trials', '99999999999999999999'], '--trials'),   # ran for ever
    (['tune', 'ri', '--noise-seeds', '1000000000'], '--noise-seeds'),
    (['tune', 'ri', '--seed', str(2 ** 32)], '--seed'),
    (['tune', 'ri', '--workers', '100000'], '--workers'),
    (['tune', 'cglp-gsore', '--wr-range', '1e-308', '3'], '--wr-range'),   # was wr_ratio
    (['design', 'ri', '--gamma', '0.5', '--wc-hz', '1e-308'], '--wc-hz'),  # NaN in brentq
    (['frf', 'ci', '--f-min-hz', '1e-308'], '--f-min-hz'),
    (['frf', 'ci', '--amplitude', 'nan'], '--amplitude'),       # was "amplitude must ..."
    (['frf', 'ci', '--excitation', 'noise', '--duration', 'nan'], '--duration'),  # exit 0
    (['predict', 'cglp-gsore', '--gamma', '0', '--freq-hz', '10'], '--gamma'),
    (['predict', 'ri', '--gamma', '0.5', '--freq-hz', '1e308'], '--freq-hz'),
    (['predict', 'ri', '--gamma', '0.5', '--freq-hz', '1e-6', '--validate'], '--freq-hz'),
    (['trajectory', '--distance', '1e308'], '--distance'),     # was "cannot convert NaN"
    (['trajectory', '--triangle', '--distance', '1e5'], '--distance'),
    (['experiment', '--seed', '99999999999999999999'], '--seed'),    # rclpy refused it
    (['identify', '--amplitude', '1e-308'], '--amplitude'),
])
def test_runs_too_large_or_ambiguous_are_refused_naming_the_flag(argv, flag, capsys):
    assert _exit_status(argv) == 2
    err = capsys.readouterr().err.strip()
    assert err.splitlines() == [err] and flag in err, err


def test_a_crossover_far_off_the_plant_is_refused_without_numpy_warnings(capsys):
    import warnings
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter('always')
        status = _exit_status(['design', 'cglp-gfore', '--gamma', '0.5', '--wc-hz', '1e-300'])
    assert status == 2
    assert not [w for w in caught if issubclass(w.category, RuntimeWarning)], caught
    err = capsys.readouterr().err.strip()
    assert err.splitlines() == [err] and '--wc-hz' in err and 'wc_hz' not in err, err


def test_a_move_too_long_to_plot_names_distance(tmp_path, capsys):
    argv = ['trajectory', '--distance', '1e12', '--plot', str(tmp_path / 't.png')]
    assert _exit_status(argv) == 2
    err = capsys.readouterr().err.strip()
    assert err.splitlines() == [err] and '--distance' in err and '--a ' not in err, err


def test_tune_on_a_stage_that_never_moves_is_one_line_before_the_study(tmp_path, capsys):
    # an amplifier limit of 1e-308 V: the linear reference's precision e_RMS is 0, and every
    # cost divided by it (was ZeroDivisionError in a worker thread, after the study began)
    argv = ['tune', 'cglp-gsore', '--trials', '1', '--no-ros', '--duration', '0.3',
            '--noise-seeds', '1', '--heldout-seeds', '1', '--saturation', '1e-308',
            '--out', str(tmp_path / 'out')]
    assert _exit_status(argv) == 2
    err = capsys.readouterr().err.strip()
    assert err.splitlines() == [err] and '--saturation' in err, err
    assert not (tmp_path / 'out' / 'study.db').exists()


def test_tune_on_an_frf_with_few_points_below_the_crossover_is_one_line(tmp_path, capsys):
    # tune has no --wc-hz: the check used args.wc_hz and raised AttributeError
    import numpy as np
    rows = ['freq_hz,re,im,coherence'] + [f'{f!r},1e-6,0,0.99'
                                          for f in np.geomspace(50.0, 4000.0, 60).tolist()]
    (tmp_path / 'frf.csv').write_text('\n'.join(rows) + '\n')
    argv = ['tune', 'cglp-gsore', '--trials', '1', '--no-ros', '--plant-frf',
            str(tmp_path / 'frf.csv'), '--out', str(tmp_path / 'out')]
    assert _exit_status(argv) == 2
    err = capsys.readouterr().err.strip()
    assert err.splitlines() == [err] and 'frf.csv' in err and 'below the crossover' in err, err
