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

"""The rt_controller's batched telemetry in a bag: unpacked, gaps in k, flags, bad layouts."""
from __future__ import annotations

import json
import re

from cglp_ros import cli
from cglp_ros.bag import analyze_bag, BagError, BagWriter
from cglp_ros.bag.msgtypes import jazzy_typestore
from cglp_ros.wire import topics as T
import numpy as np
import pytest

FS = 10_000
BATCH = 250


def telemetry_rows(samples=3000, skipped=(), seed=0):
    """
    Build telemetry rows (samples x 7) of one activation with the ticks ``skipped`` left out.

    Returns
    -------
    numpy.ndarray
        Rows ``k, t, r, y, e, u, flags`` in the order of :data:`T.RT_TELEMETRY_FIELDS`.

    """
    rng = np.random.default_rng(seed)
    k = np.setdiff1d(np.arange(samples + len(skipped)), np.asarray(skipped, np.int64))
    t = 1.7e9 + k / FS + rng.uniform(0, 20e-6, k.size)        # node clock, jittered
    r = 1e-3 * np.sin(2 * np.pi * k / FS)
    e = 1e-7 * rng.standard_normal(k.size)
    u = rng.uniform(-1, 1, k.size)
    flags = np.zeros(k.size)
    flags[::100] += T.RT_FLAG_MISSED
    flags[7] += T.RT_FLAG_SWITCH
    flags[10:13] += T.RT_FLAG_FAULT
    return np.column_stack([k, t, r, r - e, e, u, flags])


def write_telemetry_bag(path, rows, batch=BATCH, corrupt=None):
    """
    Write ``rows`` as Float64MultiArray batches; ``corrupt(i, msg)`` may spoil batch ``i``.

    Returns
    -------
    int
        Batches written.

    """
    from rosbags.rosbag2 import StoragePlugin
    store = jazzy_typestore()
    types = store.types
    writer = BagWriter(path, version=9, storage_plugin=StoragePlugin.MCAP)
    writer.open()
    conn = writer.add_connection(T.RT_TELEMETRY, T.FLOAT64_MULTI_ARRAY, typestore=store)
    dim = types['std_msgs/msg/MultiArrayDimension']
    starts = range(0, rows.shape[0], batch)
    for i, start in enumerate(starts):
        block = rows[start:start + batch]
        n = block.shape[0]
        msg = types[T.FLOAT64_MULTI_ARRAY](
            layout=types['std_msgs/msg/MultiArrayLayout'](
                dim=[dim(label=T.RT_TELEMETRY_LAYOUT, size=7, stride=7 * n),
                     dim(label='sample', size=n, stride=n)], data_offset=0),
            data=np.ascontiguousarray(block.T).reshape(-1))
        if corrupt is not None:
            corrupt(i, msg)
        writer.write(conn, int(block[0, 1] * 1e9),
                     bytes(store.serialize_cdr(msg, T.FLOAT64_MULTI_ARRAY)))
    writer.close()
    return len(starts)


def test_telemetry_batches_are_unpacked_with_gaps_and_flags_counted(tmp_path):
    skipped = [500, 501, 502, 1999]
    rows = telemetry_rows(skipped=skipped)
    batches = write_telemetry_bag(tmp_path / 'bag', rows)
    a = analyze_bag(tmp_path / 'bag')
    assert a.source == 'telemetry' and a.topics_used == [T.RT_TELEMETRY]
    assert a.samples == rows.shape[0] and a.field == 'e'
    np.testing.assert_array_equal(a.e, rows[:, 4])
    # the same formula on the same 3000 samples (equal, asserted above): numpy's
    # pairwise mean of squares rounds <= 30 times, the sqrt halves that, plus the
    # sqrt and the nm scaling: <= 17 eps a side, 64 eps for the two (measured 0);
    # the maximum is exact and each side scales it by 1e9 once: 2 eps (measured 0)
    eps = np.finfo(float).eps
    np.testing.assert_allclose(a.e_rms_nm, np.sqrt(np.mean(rows[:, 4] ** 2)) * 1e9,
                               rtol=64 * eps)
    assert a.e_max_nm == pytest.approx(np.max(np.abs(rows[:, 4])) * 1e9, rel=2 * eps)
    assert a.gaps == 2 and a.missing_samples == 4 and a.largest_gap_samples == 3
    assert a.expected_samples == rows.shape[0] + 4 and a.fs_hz == FS
    tm = a.telemetry
    assert tm['batches'] == batches and tm['skipped_batches'] == 0
    assert tm['skipped_deadlines'] == 4 and tm['activations'] == 1
    assert tm['missed_deadline'] == 30 and tm['gamma_switches'] == 1 and tm['faults'] == 3
    assert a.complete and a.stamp_source == 'telemetry'
    # the same metrics as the per-sample topics, with the simulator's skip rule
    from cglp_core.sim.metrics import metrics
    skip = analyze_bag(tmp_path / 'bag', skip_s=0.1)
    # metrics() is the code analyze_bag calls with skip_s, on the same samples: the
    # 64 eps above (measured 0)
    assert skip.e_rms_nm == pytest.approx(metrics(rows[:, 4], FS, 0.1)['e_rms'] * 1e9,
                                          rel=64 * eps)


def test_cli_reports_deadlines_and_json(tmp_path, capsys):
    write_telemetry_bag(tmp_path / 'bag', telemetry_rows(skipped=[5]))
    assert cli.main(['analyze', str(tmp_path / 'bag')]) == 0
    text = capsys.readouterr().out
    assert '1 skipped' in text and '30 missed' in text and '1 gamma switch' in text
    assert cli.main(['analyze', '--json', str(tmp_path / 'bag')]) == 0
    out = json.loads(capsys.readouterr().out)['bags'][0]
    assert out['telemetry']['skipped_deadlines'] == 1 and out['source'] == 'telemetry'


@pytest.mark.parametrize('spoil, problem', [
    (lambda m: setattr(m.layout.dim[0], 'label', 'k,t,y'), 'dim[0].label'),
    (lambda m: setattr(m.layout.dim[1], 'size', 3), 'dim[0].stride'),
    (lambda m: setattr(m, 'data', m.data[:-1]), 'values for'),
    (lambda m: setattr(m.layout, 'dim', m.layout.dim[:1]), '1 dimension'),
])
def test_a_malformed_batch_is_one_line_or_skipped_with_recover(tmp_path, capsys, spoil,
                                                               problem):
    rows = telemetry_rows()

    def corrupt(i, msg):
        if i == 3:
            spoil(msg)
    write_telemetry_bag(tmp_path / 'bag', rows, corrupt=corrupt)
    with pytest.raises(BagError, match=re.escape(problem)):
        analyze_bag(tmp_path / 'bag')
    assert cli.main(['analyze', str(tmp_path / 'bag')]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and T.RT_TELEMETRY in err and problem in err
    a = analyze_bag(tmp_path / 'bag', recover=True)
    assert a.samples == rows.shape[0] - BATCH and not a.complete
    assert a.telemetry['skipped_batches'] == 1 and a.missing_samples == BATCH
    assert any(problem in n and 'skipped' in n for n in a.notes)


def test_telemetry_of_two_activations_counts_both_starts(tmp_path):
    first, second = telemetry_rows(1000), telemetry_rows(800, skipped=[0, 1], seed=1)
    second[:, 1] += 5.0                                     # activated again 5 s later
    write_telemetry_bag(tmp_path / 'bag', np.concatenate([first, second]))
    tm = analyze_bag(tmp_path / 'bag').telemetry
    assert tm['activations'] == 2 and tm['skipped_deadlines'] == 2 and tm['first_k'] == 0
