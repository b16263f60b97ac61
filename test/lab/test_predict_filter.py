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


"""``cglp predict --reset-filter-hz``: the shaping-filter prediction against the kernel."""
from __future__ import annotations

import json

from cglp_ros.cli import main
import pytest

pytestmark = pytest.mark.timeout(300)


def _run(capsys, *argv):
    code = main(list(argv))
    out = capsys.readouterr()
    return code, out.out, out.err


def test_filtered_prediction_matches_the_kernel_filter_in_the_time_domain(capsys):
    # a 100 Hz trigger filter lags e by 22 deg at 40 Hz: the resets move that far
    code, out, _ = _run(capsys, 'predict', 'cglp-gfore', '--gamma', '0.4', '--freq-hz', '20',
                        '40', '--reset-filter-hz', '100', '--validate', '--json')
    assert code == 0
    filtered = json.loads(out)
    code, out, _ = _run(capsys, 'predict', 'cglp-gfore', '--gamma', '0.4', '--freq-hz', '40',
                        '--json')
    plain = json.loads(out)[0]
    for row in filtered:
        v = row['validation']
        assert row['reset_filter_hz'] == 100.0
        # the pseudo-sensitivity's own error with two resets per period (0.2 % measured)
        assert abs(v['rel_error']) < 0.01, row
        assert v['resets_per_period'] == pytest.approx(row['resets_per_period'])
        assert v['valid']
    # the filter matters: the plain prediction misses the filtered loop by more than 4 %
    sim_40 = filtered[1]['validation']['sim_s_inf']
    assert abs(plain['s_inf'] / sim_40 - 1.0) > 0.04
    assert abs(filtered[1]['s_inf'] / sim_40 - 1.0) < 0.01


def test_rows_carry_the_predicted_reset_events(capsys):
    code, out, _ = _run(capsys, 'predict', 'cglp-gfore', '--gamma', '0', '--freq-hz', '5',
                        '20', '--json')
    assert code == 0
    rows = json.loads(out)
    # SPEC section 9 and the toolbox: 6 resets per period at 5 Hz once the count settles
    assert [r['resets_per_period'] for r in rows] == [6, 6]
    assert all(r['resets_settled'] for r in rows)
    for r in rows:
        assert r['sigma_t_pct'] > 0 and r['sigma_d_pct'] > 100     # several crossings: > 100
    code, out, _ = _run(capsys, 'predict', 'cglp-gfore', '--gamma', '0', '--freq-hz', '5')
    assert code == 0 and 'sig_t%' in out and 'resets' in out


@pytest.mark.parametrize('argv, words', [
    (['cglp-gfore', '--gamma', '0.4', '--reset-filter-hz', '5000'], ('--reset-filter-hz',
                                                                     'Nyquist')),
    (['cglp-gfore', '--gamma', '0.4', '--reset-filter-hz', '7000', '--validate'],
     ('--reset-filter-hz', 'Nyquist')),
    (['cglp-gfore', '--gamma', '0.4', '--reset-filter-hz', '-1'], ('--reset-filter-hz',)),
    (['linear', '--reset-filter-hz', '100'], ('--reset-filter-hz', 'linear', 'never resets')),
])
def test_bad_filter_flags_are_one_line_naming_the_flag(capsys, argv, words):
    try:
        code = main(['predict', *argv, '--freq-hz', '10'])
    except SystemExit as exc:           # argparse refuses a negative value while parsing
        code = exc.code
    err = capsys.readouterr().err
    assert code == 2
    lines = err.strip().splitlines()
    assert len(lines) == 1 and all(w in lines[0] for w in words), err
