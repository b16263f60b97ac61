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


"""``cglp analyze`` finds the signals of a namespaced bag by itself, or says which to choose."""
from __future__ import annotations

import json

from cglp_ros import cli
from cglp_ros.bag import analyze_bag, BagError, read_signal
from cglp_ros.bag.writer import write_signal_bag
import numpy as np
import pytest

FS = 10e3
N = 200
STAMPS = (np.arange(N) * 1e9 / FS).astype(np.int64)
E = {'/axis1': np.full(N, 3e-9), '/axis2': np.full(N, 4e-9)}    # e_RMS 3 nm and 4 nm
# the RMS of N equal samples against its exact value: numpy's mean of 200 squares
# (8-way blocks of 128) rounds ~17 times, the sqrt halves that, then the nm
# scaling: 16 eps (measured 1); a sample lost or doubled is 0.25 % off
RMS_REL = 16 * np.finfo(float).eps


def _bag(path, namespaces, diagnostics=True):
    signals = {}
    for ns in namespaces:
        signals[f'{ns}/cglp/error'] = (STAMPS, E.get(ns, np.full(N, 5e-9)))
        signals[f'{ns}/cglp/reference'] = (STAMPS, np.zeros(N))
    # /diagnostics is absolute: an axis's recorder also gets the other axes' statuses
    diags = [(STAMPS[-1], [(0, f'{ns}/controller: control loop', 'active')
                           for ns in ('/axis1', '/axis2')] + [(2, 'cglp controller', 'old')])]
    write_signal_bag(path, signals, diagnostics=diags if diagnostics else ())
    return path


def test_the_one_namespace_of_a_bag_is_found_by_suffix(tmp_path):
    bag = _bag(tmp_path / 'b', ['/axis1'])
    a = analyze_bag(bag)
    assert a.topics_used == ['/axis1/cglp/error'] and a.samples == N
    assert a.e_rms_nm == pytest.approx(3.0, rel=RMS_REL)
    # the other axis's status is left out; a name without a node path is kept
    names = sorted(e['name'] for e in a.diagnostics['entries'])
    assert names == ['/axis1/controller: control loop', 'cglp controller']
    t, e = read_signal(bag, 'cglp/error')
    assert len(t) == N and e[0] == 3e-9


def test_root_namespace_bags_read_as_before(tmp_path):
    bag = _bag(tmp_path / 'b', [''])
    a = analyze_bag(bag)
    assert a.topics_used == ['/cglp/error'] and a.e_rms_nm == pytest.approx(5.0, rel=RMS_REL)


def test_two_namespaces_are_one_line_naming_them_and_the_flag(tmp_path, capsys):
    bag = _bag(tmp_path / 'b', ['/axis1', '/axis2'])
    assert cli.main(['analyze', str(bag)]) == 2
    err = capsys.readouterr().err
    assert err.count('\n') == 1, err
    assert 'cglp/error is in 2 namespaces' in err and '/axis1/cglp/error' in err
    assert '/axis2/cglp/error' in err and '--error-topic' in err
    # choosing one answers; the other axis's signals and statuses stay out
    assert cli.main(['analyze', str(bag), '--error-topic', '/axis2/cglp/error', '--json']) == 0
    (out,) = json.loads(capsys.readouterr().out)['bags']
    assert out['samples'] == N and out['e_rms_nm'] == pytest.approx(4.0, rel=RMS_REL)
    # the chosen error topic's namespace is where the other signals are looked for
    a = analyze_bag(bag, error_topic='/axis1/cglp/error', source='reference-position',
                    position_topic='cglp/reference')
    assert a.topics_used == ['/axis1/cglp/reference'] * 2 and a.e_rms_nm == 0.0
    # nothing chosen: an ambiguous reference names its own flag
    with pytest.raises(BagError, match='choose one with --reference-topic'):
        analyze_bag(bag, error_topic=None, source='reference-position')


def test_a_relative_topic_missing_from_the_bag_is_named_as_given(tmp_path, capsys):
    bag = _bag(tmp_path / 'b', ['/axis1'], diagnostics=False)
    assert cli.main(['analyze', str(bag), '--error-topic', 'cglp/other',
                     '--from', 'error']) == 2
    err = capsys.readouterr().err
    assert '--error-topic: cglp/other is not a topic of' in err
    assert '(topics in the bag: /axis1/cglp/error (200), /axis1/cglp/reference (200))' in err
