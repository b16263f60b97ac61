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

"""In-process bringup: the lockstep ROS loop reproduces the offline simulation exactly."""
from __future__ import annotations

from cglp_core.design import design_from_params
from cglp_core.sim.experiment import ExperimentConfig
from cglp_ros.bringup import read_bag_signal, run_lockstep
from cglp_ros.lab.experiments import run_experiment
import numpy as np
import pytest

pytest.importorskip('rclpy')   # the imports above do not need it; the tests do

pytestmark = pytest.mark.timeout(180)


def offline(element, gamma, test, duration, stage):
    return run_experiment(design_from_params(element, gamma),
                          ExperimentConfig(test=test, duration=duration, stage=stage))


def test_tracking_2s_equals_offline_and_the_bag(ros_domain_id, tmp_path):
    bag = tmp_path / 'bag'
    res = run_lockstep('cglp-gsore', 0.2, 'tracking', 2.0, stage='spyder', bag_path=bag,
                       domain_id=ros_domain_id)
    ref = offline('cglp-gsore', 0.2, 'tracking', 2.0, 'spyder')
    assert not ref.diverged and ref.samples == 20000
    assert res.samples == 20000 and res.controller_state == 'active'
    np.testing.assert_array_equal(res.e, ref.e)           # the same operations: bit for bit
    np.testing.assert_array_equal(res.u, ref.u)
    k, e_bag = read_bag_signal(bag)                        # what the recorder wrote
    np.testing.assert_array_equal(k, np.arange(20000))
    np.testing.assert_array_equal(e_bag, ref.e)
    k_u, u_bag = read_bag_signal(bag, '/cglp/command', 'effort')
    # a loaded machine may put u_k on the wire twice (the stage resent y_k after
    # 0.1 s without u_k, and the controller answered it with u_k again); the bag
    # holds what was sent: every k, each message the offline u_k bit for bit
    np.testing.assert_array_equal(np.unique(k_u), np.arange(20000))
    np.testing.assert_array_equal(u_bag, ref.u[k_u])


def test_precision_equals_offline_and_repeats_in_one_process(ros_domain_id):
    ref = offline('ri', 0.4, 'precision', 0.5, 'spyder')
    for _ in range(2):                                     # reusable: fresh context per run
        res = run_lockstep('ri', 0.4, 'precision', 0.5, stage='spyder',
                           domain_id=ros_domain_id, collect_u=False)
        assert res.samples == 5000
        np.testing.assert_array_equal(res.e, ref.e)       # bit for bit, as offline
    assert res.wall_s > 0 and res.samples_per_s > 0


def test_divergence_stops_the_stage(ros_domain_id):
    # a 100 nm error limit is below the tracking error: the monitor trips
    res = run_lockstep('linear', 1.0, 'tracking', 1.0, stage='nominal',
                       params={'controller.e_limit': 1e-7,
                               'controller.divergence_hold_samples': 50},
                       domain_id=ros_domain_id)
    assert res.controller_state == 'inactive'
    assert res.samples < 10000
    assert res.u[res.samples - 1] == 0.0                   # the detection sample got 0 V
    status = res.diagnostics['/controller: control loop']
    assert status[0] == 2 and 'diverged' in status[1], status
    stage = res.diagnostics['/stage_sim: stage'][2]
    assert int(stage['sample']) == res.samples            # the stage stopped there
    assert any('diverged' in m for _, m in res.messages)


def test_realtime_mode_reports_timing(ros_domain_id):
    """
    Check the topic-based realtime mode's accounting, closed share and error.

    The shared machine promises nothing about timing (issue 11: 13 % to 76 % of the
    samples missed, runs that are practically open loop), so nothing here is a
    wall-clock threshold.  What a user needs is that every sample is accounted for:
    each index from the first sample the controller took to its last was closed,
    faulted (0 V) or counted as missed, every closed sample's error reached the
    monitor, and the closed share and the error can be read off the run.
    """
    samples = 5000
    res = run_lockstep('cglp-gfore', 0.5, 'tracking', 0.5, stage='nominal', mode='realtime',
                       params={'diagnostics_period_s': 0.1, 'controller.amplifier_limit': 10.0},
                       domain_id=ros_domain_id,
                       timeout_s=30.0)
    ctrl = res.diagnostics['/controller: control loop'][2]
    stage = res.diagnostics['/stage_sim: stage'][2]
    for key in ('missed_samples', 'late_references', 'latency_p50_us', 'latency_p99_us',
                'resets_per_s', 'saturation_time_s', 'duplicate_samples'):
        assert key in ctrl, key
    for key in ('late_commands', 'missed_ticks', 'latency_p50_us', 'latency_p99_us',
                'end_stop_hits'):
        assert key in stage, key
    loop, stepper = res.final_status['controller'], res.final_status['stage']
    assert stepper['finished'] and stepper['sample'] == samples
    assert 0 <= stepper['missed_ticks'] < samples        # none counted after the end
    assert loop['restarts'] == 0 and loop['out_of_order_samples'] == 0
    assert loop['duplicate_samples'] == 0
    # the counters add up: every index the controller saw is closed, faulted or missed
    first, last = loop['first_sample'], loop['sample']
    assert 0 <= first <= last < samples
    assert loop['samples'] + loop['faulted_samples'] + loop['missed_samples'] \
        == last - first + 1, loop
    # nothing closed was silently dropped on the way out: each closed sample's error arrived
    assert res.samples == loop['samples'] > 0
    # the closed share and the error are reported (their values are the machine's)
    closed_share = loop['samples'] / samples
    e = res.e[np.isfinite(res.e)]
    # each closed sample's error sits at its own index k (realtime: not from 0)
    assert e.size == res.samples
    e_rms = float(np.sqrt(np.mean(e ** 2)))
    assert 0 < closed_share <= 1 and np.isfinite(e_rms)
    assert int(ctrl['samples']) <= loop['samples']       # the last diagnostics: a period old
    print(f'realtime: {closed_share:.1%} of {samples} samples closed, '
          f'{loop["missed_samples"]} missed, {loop["faulted_samples"]} faulted, '
          f'{samples - 1 - last} in flight at the end, e_RMS {e_rms * 1e9:.4g} nm')
