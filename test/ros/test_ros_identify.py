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
Identification over ROS: the identifier node against stage_sim in lockstep, via a bag.

Truth: the offline identification of the same stage with the same excitation
(the ROS run must be it, sample for sample), the bag's samples, and scipy's
ZOH discretization of the SPEC model.
"""
from __future__ import annotations

import json

from cglp_core.design import design_from_params
from cglp_core.model.frf_data import FRFData
from cglp_core.model.plant import MODEL_DEN, MODEL_NUM_UM_PER_V, UM
from cglp_ros.cli import main
from cglp_ros.lab.identify import identify
from cglp_ros.wire import topics as T
import numpy as np
import pytest
import scipy.signal
from stage_sim.physics import make_stage

pytest.importorskip('rclpy')

pytestmark = [pytest.mark.timeout(300), pytest.mark.slow]

FS = 10e3


def zoh_model_response(freq_hz):
    num, den, _ = scipy.signal.cont2discrete(([MODEL_NUM_UM_PER_V * UM], list(MODEL_DEN)),
                                             1 / FS, method='zoh')
    return scipy.signal.freqz(num.ravel(), den, worN=freq_hz, fs=FS)[1]


def _bag_signal(bag, topic, field):
    """``(k, values)`` of one JointState field of the bag (the recorder's layout is its own)."""
    from cglp_ros.bag.reader import open_bag
    signal = open_bag(bag).signal(topic, f'{field}[0]')
    return signal.samples(FS), signal.values


def test_open_loop_over_ros_is_the_offline_identification(ros_domain_id, tmp_path, request):
    from cglp_ros.bringup import run_identification
    from cglp_ros.lab.identify_ros import identify_from_bag
    bag = tmp_path / 'bag'
    run = run_identification('nominal', bag, amplitude=1.0, duration=4.0,
                             domain_id=ros_domain_id)
    assert run.why == 'finished' and run.identifier_status['state'] == 'finished'
    frf = identify_from_bag(bag)
    offline = identify(make_stage('nominal', FS), 'multisine', amplitude=1.0, duration=4.0)
    np.testing.assert_array_equal(frf.omega, offline.omega)
    # the stage node steps the offline stage model with the plan's samples in lockstep,
    # and the bag stores them as exact doubles: estimate_record runs on the same samples
    # as offline, on this machine in this run: the same bits
    np.testing.assert_array_equal(frf.response, offline.response)
    np.testing.assert_array_equal(frf.coherence, offline.coherence)
    # the bag holds every command of the record, and they are the plan's excitation
    k, u = _bag_signal(bag, T.COMMAND, 'effort')
    n = run.samples
    # a command may be there twice: the lockstep stage sends y_k again when u_k is late,
    # and the identifier answers it again -- with the same value
    ks, first = np.unique(k, return_index=True)
    np.testing.assert_array_equal(ks[:n], np.arange(n))
    np.testing.assert_array_equal(u, u[first][np.searchsorted(ks, k)])
    u = u[first]
    assert np.max(np.abs(u[:n])) == pytest.approx(1.0)
    # against the ZOH-sampled model: within 5 % (median, 10 Hz - 1 kHz), coherence > 0.95
    f = frf.freq_hz
    band = (f >= 10.0) & (f <= 1000.0)
    rel = np.abs(frf.response[band] / zoh_model_response(f[band]) - 1.0)
    assert band.sum() > 50 and np.median(rel) < 0.05 and np.min(frf.coherence[band]) > 0.95
    # cglp identify --from-bag writes the CSV, and cglp design --plant-frf designs on it
    csv = tmp_path / 'frf.csv'
    capsys = request.getfixturevalue('capsys')     # only now: the executor needs the real stderr
    assert main(['identify', '--from-bag', str(bag), '--out', str(csv), '--json']) == 0
    out = json.loads(capsys.readouterr().out)
    assert out['bag'] == str(bag) and out['first_sample'] == 0
    assert out['vs_zoh_model']['median_rel_error'] < 0.05
    assert main(['design', 'cglp-gfore', '--gamma', '0.5', '--plant-frf', str(csv),
                 '--json']) == 0
    designed = json.loads(capsys.readouterr().out.splitlines()[0])
    data = FRFData.from_csv(csv)
    direct = design_from_params('cglp-gfore', 0.5, plant=data)
    assert designed['kp'] == pytest.approx(direct.kp, rel=1e-9)
    assert designed['pm_deg'] == pytest.approx(direct.pm_deg, abs=1e-6)


def test_closed_loop_noise_over_ros_is_the_offline_identification(ros_domain_id, tmp_path):
    from cglp_ros.bringup import run_identification
    from cglp_ros.lab.identify_ros import identify_from_bag
    bag = tmp_path / 'bag'
    run = run_identification('nominal', bag, excitation='noise', amplitude=1.0, duration=4.0,
                             seed=3, closed_loop=True, domain_id=ros_domain_id)
    assert run.why == 'finished'
    frf = identify_from_bag(bag)
    offline = identify(make_stage('nominal', FS), 'noise', amplitude=1.0, duration=4.0, seed=3,
                       closed_loop=True)
    assert frf.info['closed_loop'] and frf.info['estimator'] == 'S_yd/S_ud'
    np.testing.assert_allclose(frf.response, offline.response, rtol=1e-9, atol=0)
    np.testing.assert_allclose(frf.coherence, offline.coherence, rtol=0, atol=1e-9)
    # the injected excitation is the reference's feedforward, the reference stays at 0
    k, d = _bag_signal(bag, T.REFERENCE, 'effort')
    _, r = _bag_signal(bag, T.REFERENCE, 'position')
    assert np.all(r == 0.0) and np.max(np.abs(d[:run.samples])) == pytest.approx(1.0)


def test_a_start_at_the_end_stop_excites_nothing_and_the_bag_says_why(ros_domain_id, tmp_path):
    from cglp_core.errors import InputError
    from cglp_ros.bringup import run_identification
    from cglp_ros.lab.identify_ros import identify_from_bag
    bag = tmp_path / 'bag'
    # the plan is checked from 0 m; the stage is found at its 1 mm stop at the first sample
    run = run_identification('spyder', bag, amplitude=2.0, duration=0.5, f_min_hz=20.0,
                             closed_loop=True, params={'stage_sim.initial_position': 1.0e-3},
                             domain_id=ros_domain_id)
    assert run.why == 'finished'
    _, d = _bag_signal(bag, T.REFERENCE, 'effort')
    assert d.size > 0 and np.all(d == 0.0)      # not even the preview carried the excitation
    with pytest.raises(InputError, match='refused to excite the stage: .*at or beyond the end '
                                         r'stops \+/-0.001 m'):
        identify_from_bag(bag)


def test_identifier_refuses_a_plan_beyond_the_stage_limits(ros_context):
    from cglp_ros.nodes.identifier import IdentifierNode
    from cglp_ros.params import ParamError
    from rclpy.parameter import Parameter
    # 20 V fits the spyder amplifier (60 V) but the predicted motion reaches the 1 mm stops
    with pytest.raises(ParamError, match='end stops at .*end_stop'):
        IdentifierNode(context=ros_context, parameter_overrides=[
            Parameter('amplitude', value=20.0), Parameter('duration', value=4.0)])
    with pytest.raises(ParamError, match=r'amplifier limit \(saturation\) 10 V'):
        IdentifierNode(context=ros_context, parameter_overrides=[
            Parameter('amplitude', value=12.0), Parameter('duration', value=4.0),
            Parameter('amplifier_limit', value=10.0)])
    # the start position counts: 0.9 mm from centre leaves 0.1 mm to the stops, and 2 V
    # moves the stage by 0.12 mm (times the margin 1.5); from the centre it is accepted
    IdentifierNode(context=ros_context, parameter_overrides=[
        Parameter('amplitude', value=2.0), Parameter('duration', value=4.0)]).destroy_node()
    with pytest.raises(ParamError, match='end stops'):
        IdentifierNode(context=ros_context, parameter_overrides=[
            Parameter('amplitude', value=2.0), Parameter('duration', value=4.0),
            Parameter('initial_position', value=0.9e-3)])


def test_identifier_main_refusal_is_one_line(ros_domain_id, capsys):
    from cglp_ros.nodes.identifier import main as identifier_main
    code = identifier_main(['identifier', '--ros-args', '-p', 'amplitude:=20.0', '-p',
                            'duration:=4.0'])
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 2
    assert len([line for line in err if 'end_stop' in line]) == 1, err


def test_experiment_designed_on_the_identified_frf(ros_domain_id, tmp_path, request):
    from cglp_core.design import design_same_bandwidth, reference_design
    from cglp_core.model.plant import stage_model
    out = tmp_path / 'run'
    assert main(['experiment', '--design-on', 'identified', '--elements', 'ri', '--gammas',
                 '0.4', '--tests', 'tracking', '--duration', '0.5', '--out', str(out)]) == 0
    results = json.loads((out / 'results.json').read_text())
    assert results['config']['design_on'] == 'identified'
    ident = results['identification']
    frf = FRFData.from_csv(out / ident['csv'])
    # the sweep ran on the FRF: the designs are cglp_core's designs on that data
    reference = reference_design(plant=frf)
    ri = design_same_bandwidth('ri', 0.4, reference, frf)
    by_element = {d['element']: d for d in results['designs']}
    assert by_element['linear']['pm_deg'] == pytest.approx(reference.pm_deg, abs=1e-9)
    assert by_element['ri']['kp'] == pytest.approx(ri.kp, rel=1e-9)
    # the reference PID on each plant, and the bandwidth-goal sweep on each
    model = stage_model()
    assert ident['reference']['model']['pm_deg'] == pytest.approx(
        reference_design(plant=model).pm_deg, abs=1e-9)
    assert ident['reference']['identified']['g_pre_db'] == pytest.approx(
        reference.g_pre_db, abs=1e-9)
    row = next(r for r in ident['bandwidth_sweep'] if r['element'] == 'ri'
               and r['gamma'] == 0.4)
    for name, plant in (('model', model), ('identified', frf)):
        direct = design_from_params('ri', 0.4, goal='bandwidth', plant=plant)
        assert row[name]['wc_hz'] == pytest.approx(direct.wc / (2 * np.pi), rel=1e-9)
    # identified on spyder: the ZOH lag costs the reference about 1.8 deg at 100 Hz.  This
    # checks the FRF's phase against the model: a one-sample shift of the position against
    # the command in the bag gives -1.9 (or +5.3), an FRF without the ZOH lag -0.06.  It is
    # blind to gain, which the reference's Kp absorbs; the nominal tests check magnitude.
    assert 1.0 < ident['reference']['model']['pm_deg'] - \
        ident['reference']['identified']['pm_deg'] < 2.5
    report = (out / 'report.md').read_text()
    assert '## Designed on the identified FRF' in report
    assert '![identified FRF against the model](identified_frf.png)' in report
    assert f'| reset integrator | 0.4 | {row["model"]["wc_hz"]:.2f} | ' \
           f'{row["identified"]["wc_hz"]:.2f} |' in report
    assert (out / 'identified_frf.png').stat().st_size > 10000
    # the identification's bag re-estimates to the CSV; a sweep run's bag is no identification
    capsys = request.getfixturevalue('capsys')
    again = tmp_path / 'again.csv'
    assert main(['identify', '--from-bag', str(out / ident['bag']), '--out', str(again)]) == 0
    np.testing.assert_array_equal(FRFData.from_csv(again).response, frf.response)
    capsys.readouterr()
    assert main(['identify', '--from-bag', str(out / 'bags' / 'linear_g1.0_tracking')]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "no 'identification' status" in err
