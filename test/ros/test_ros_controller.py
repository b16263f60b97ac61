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
The controller node over real DDS, driven sample by sample by a test-side stage.

The harness (test/ros_harness.py) publishes r_k and y_k, waits for u_k and
steps a nominal stage model, so each test can replay the same loop offline
with ``RuntimeController`` and compare the command sequences exactly.
"""
from __future__ import annotations

import math
from pathlib import Path
import sys

import numpy as np
import pytest

sys.path.insert(0, str(Path(__file__).parents[1]))   # test/: the shared helpers
pytest.importorskip('rclpy')

from ros_harness import Harness, make_plant, offline_controller, tracking_signals  # noqa: E402

pytestmark = pytest.mark.timeout(120)

N = 600


@pytest.fixture
def harness(ros_context):
    h = Harness(ros_context, {'element': 'cglp-gfore', 'gamma': 0.5,
                              'lockstep_stall_timeout_s': 0.1,
                              'diagnostics_period_s': 3600.0})
    yield h
    h.close()


def run_loop(h, r, ff, start, stop, plant, on_sample=None, y_override=None):
    """Close the loop through the node for samples start..stop-1; returns the commands."""
    us = []
    for k in range(start, stop):
        y = plant.measure()
        if y_override is not None and k in y_override:
            y = y_override[k]
        u = h.step(k, y, r[k], ff[k])
        assert u is not None, f'no command for sample {k}'
        us.append(u)
        plant.step(u)
        if on_sample is not None:
            on_sample(k)
    return us


def offline_loop(rc, r, ff, start, stop, plant, skip=(), events=None):
    us = []
    for k in range(start, stop):
        if events and k in events:
            events[k](rc)
        y = plant.measure()
        if k in skip:
            u = 0.0
        else:
            u = rc.step(r[k] - y, ff[k])
        us.append(u)
        plant.step(u)
    return us


def test_rejected_gamma_leaves_the_controller_untouched(harness):
    r, ff = tracking_signals(N)
    plant = make_plant(r[0])
    us = run_loop(harness, r, ff, 0, 300, plant)
    results = harness.set_params(gamma=2.0)               # outside [-1, 1]
    assert len(results) == 1 and not results[0].successful
    assert 'gamma' in results[0].reason and '1.0' in results[0].reason, results[0].reason
    results = harness.set_params(gamma=-1.0)              # alpha unbounded for CgLp
    assert not results[0].successful
    assert 'gamma' in results[0].reason and '(-1, 1]' in results[0].reason, results[0].reason
    results = harness.set_params(u_max=20.0)              # needs reconfiguration
    assert not results[0].successful and 'read-only' in results[0].reason
    results = harness.set_params(e_limit=0.0)             # lower bound is open
    assert not results[0].successful and 'e_limit' in results[0].reason
    assert harness.ctrl.get_parameter('gamma').value == 0.5
    us += run_loop(harness, r, ff, 300, N, plant)
    expected = offline_loop(offline_controller(), r, ff, 0, N, make_plant(r[0]))
    assert us == expected                                  # exactly the untouched controller


def test_live_gamma_change_is_bumpless(harness):
    r, ff = tracking_signals(N)
    plant = make_plant(r[0])
    us = run_loop(harness, r, ff, 0, 300, plant)
    results = harness.set_params(gamma=0.2)
    assert results[0].successful, results[0].reason
    us += run_loop(harness, r, ff, 300, N, plant)
    assert harness.ctrl.gamma_switches == [300]
    assert harness.ctrl.ctrl.gamma == pytest.approx(0.2)
    expected = offline_loop(offline_controller(), r, ff, 0, N, make_plant(r[0]),
                            events={300: lambda rc: rc.set_gamma(0.2)})
    assert us == expected
    du = np.abs(np.diff(us))
    assert du[299] <= 1.5 * max(du[:299].max(), du[300:].max())


def test_nonfinite_measurement_gives_zero_volts_and_recovers(harness):
    r, ff = tracking_signals(N)
    plant = make_plant(r[0])
    bad = {k: (math.nan if k % 2 else math.inf) for k in range(200, 205)}
    us = run_loop(harness, r, ff, 0, N, plant, y_override=bad)
    assert [us[k] for k in bad] == [0.0] * len(bad)
    assert all(math.isfinite(u) for u in us)
    assert not any(k in harness.e for k in bad)            # no error sample for bad input
    harness.wait(lambda: any('recovered' in d[1] for d in harness.diags))
    errors = [d for d in harness.diags if d[0] == 2 and 'non-finite measurement' in d[1]]
    assert errors, harness.diags
    assert any(d[0] == 0 and 'recovered at sample 205' in d[1] for d in harness.diags)
    # the state was not touched: the offline loop simply skips those samples
    expected = offline_loop(offline_controller(), r, ff, 0, N, make_plant(r[0]), skip=bad)
    assert us == expected
    status = harness.ctrl.status_values()
    assert status['nonfinite_measurements'] == len(bad)
    assert status['faulted_samples'] == len(bad)          # consumed without an error sample
    assert status['samples'] == N - len(bad)
    assert harness.wait(lambda: len(harness.e) == N - len(bad))


def test_nonfinite_reference(harness):
    r, ff = tracking_signals(N)
    r = r.copy()
    r[100] = math.nan
    ff = ff.copy()
    ff[101] = math.inf
    plant = make_plant(r[0])
    us = run_loop(harness, r, ff, 0, 200, plant)
    assert us[100] == 0.0 and us[101] == 0.0 and all(math.isfinite(u) for u in us)
    assert harness.ctrl.counts['nonfinite_references'] == 2
    # the diagnostic is data on a topic: wait for it, with a deadline, not for a time
    assert harness.wait(lambda: any(d[0] == 2 and 'non-finite reference' in d[1]
                                    for d in harness.diags), 10.0), harness.diags


def test_duplicate_and_out_of_order_samples_are_ignored_and_counted(harness):
    r, ff = tracking_signals(N)
    plant = make_plant(r[0])
    us = run_loop(harness, r, ff, 0, 50, plant)
    n_commands = len(harness.u)
    harness.send_encoder(49, 0.0)                          # duplicate
    harness.send_encoder(20, 0.0)                          # out of order
    harness.spin_for(0.1)
    assert len(harness.u) == n_commands
    us += run_loop(harness, r, ff, 50, 100, plant)
    assert harness.ctrl.counts['duplicate_samples'] == 1
    assert harness.ctrl.counts['out_of_order_samples'] == 1
    expected = offline_loop(offline_controller(), r, ff, 0, 100, make_plant(r[0]))
    assert us == expected


def test_stalled_trajectory_is_reported_and_waited_for(harness):
    """Lockstep: no r_k is an ERROR naming the trajectory; no 0 V, the run goes on unchanged."""
    r, ff = tracking_signals(N)
    plant = make_plant(r[0])
    us = run_loop(harness, r, ff, 0, 100, plant)
    harness.send_encoder(100, plant.measure())             # y_100 without r_100
    assert harness.wait(lambda: any(d[0] == 2 and 'trajectory stalled' in d[1]
                                    for d in harness.diags), 5.0), harness.diags
    assert 100 not in harness.u                            # no 0 V: the stage waits too
    harness.send_reference(100, r[100], ff[100])           # the trajectory is back
    assert harness.wait(lambda: 100 in harness.u, 5.0)
    us.append(harness.u[100])
    plant.step(harness.u[100])
    us += run_loop(harness, r, ff, 101, 200, plant)
    assert any('recovered at sample 100' in d[1] for d in harness.diags)
    assert us == offline_loop(offline_controller(), r, ff, 0, 200, make_plant(r[0]))
    assert harness.ctrl.counts['faulted_samples'] == 0 and harness.ctrl.counts['stalls'] == 1
    harness.ctrl.publish_diagnostics()                     # the count is on /diagnostics
    assert harness.wait(lambda: harness.diags and
                        harness.diags[-1][2].get('stalls') == '1')


def test_stalled_stage_is_reported(harness):
    r, ff = tracking_signals(N)
    plant = make_plant(r[0])
    run_loop(harness, r, ff, 0, 50, plant)
    # no encoder sample: the stall report comes after lockstep_stall_timeout_s (0.1 s);
    # wait for it with a deadline (0.4 s of waiting failed once under the hunt's load)
    assert harness.wait(lambda: any(d[0] == 2 and 'stage stalled' in d[1]
                                    for d in harness.diags), 10.0), harness.diags
    run_loop(harness, r, ff, 50, 60, plant)
    assert any('recovered at sample 50' in d[1] for d in harness.diags)


def test_divergence_commands_zero_and_deactivates(harness):
    r, ff = tracking_signals(N)
    plant = make_plant(r[0])
    assert harness.set_params(e_limit=1e-9, divergence_hold_samples=10)[0].successful
    us = []
    for k in range(30):
        u = harness.step(k, plant.measure() + 1e-6, r[k], ff[k], timeout=1.0)
        if u is None:
            break
        us.append(u)
        plant.step(u)
    assert len(us) == 10 and us[-1] == 0.0                 # detection sample commanded 0 V
    assert harness.ctrl.state_label == 'inactive' and not harness.ctrl.active
    harness.wait(lambda: any('diverged' in d[1] for d in harness.diags if d[0] == 2), 10.0)
    msgs = [d[1] for d in harness.diags if d[0] == 2]
    assert any('diverged' in m and '|e| > 1e-09 m for 10 samples' in m for m in msgs), msgs
    # lifecycle state through the real GetState service
    from lifecycle_msgs.srv import GetState
    client = harness.node.create_client(GetState, '/controller/get_state')
    assert client.wait_for_service(5.0)
    state = harness.call(client.call_async(GetState.Request()))
    assert state.current_state.label == 'inactive'


# ---------------------------------------------------------------- realtime gamma change
@pytest.fixture
def rt_harness(ros_context):
    # a long stall timeout: the test pauses between samples
    h = Harness(ros_context, {'element': 'cglp-gfore', 'gamma': 0.5, 'mode': 'realtime',
                              'stall_timeout_factor': 1000.0,
                              'diagnostics_period_s': 3600.0})
    yield h
    h.close()


def rt_loop(h, r, ff, start, stop, plant):
    """Run the realtime node, which closes on what it holds: hand it r_k before y_k."""
    us = []
    for k in range(start, stop):
        h.send_reference(k, r[k], ff[k])
        assert h.wait(lambda: k in h.ctrl.refs), f'reference {k} not received'
        h.send_encoder(k, plant.measure())
        assert h.wait(lambda: k in h.u), f'no command for sample {k}'
        us.append(h.u[k])
        plant.step(h.u[k])
    return us


def _gate_prepare(monkeypatch, ctrl, fail=None):
    """Hold ``ctrl.prepare_gamma`` in its worker until the test releases it."""
    import threading
    release, entered, threads = threading.Event(), threading.Event(), []
    original = ctrl.prepare_gamma

    def gated(gamma):
        threads.append(threading.current_thread())
        entered.set()
        if not release.wait(60.0):
            raise RuntimeError('never released')
        if fail is not None:
            raise fail
        return original(gamma)

    monkeypatch.setattr(ctrl, 'prepare_gamma', gated)
    return release, entered, threads


def test_realtime_gamma_change_redesigns_off_the_executor(rt_harness, monkeypatch):
    import threading
    h = rt_harness
    r, ff = tracking_signals(N)
    plant = make_plant(r[0])
    us = rt_loop(h, r, ff, 0, 200, plant)
    release, entered, threads = _gate_prepare(monkeypatch, h.ctrl.ctrl)
    results = h.set_params(gamma=0.2)
    # the callback answered while the redesign is still held in its worker thread
    assert results[0].successful, results[0].reason
    assert entered.is_set() and not release.is_set()
    assert threads[0] is not threading.main_thread()
    assert h.ctrl.get_parameter('gamma').value == 0.2
    assert h.ctrl.ctrl.gamma == 0.5 and h.ctrl.gamma_switches == []
    us += rt_loop(h, r, ff, 200, 300, plant)              # the old controller keeps running
    release.set()
    worker = h.ctrl._gamma_worker
    assert h.wait(lambda: not worker.is_alive(), 30.0)
    us += rt_loop(h, r, ff, 300, N, plant)                # armed at 300, switched there
    assert h.ctrl.gamma_switches == [300]
    assert h.ctrl.ctrl.gamma == pytest.approx(0.2)
    expected = offline_loop(offline_controller(), r, ff, 0, N, make_plant(r[0]),
                            events={300: lambda rc: rc.set_gamma(0.2)})
    assert us == expected
    assert h.ctrl.counts['late_references'] == 0


def test_realtime_gamma_redesign_failure_keeps_the_controller(rt_harness, monkeypatch):
    h = rt_harness
    r, ff = tracking_signals(N)
    plant = make_plant(r[0])
    us = rt_loop(h, r, ff, 0, 200, plant)
    release, entered, _ = _gate_prepare(monkeypatch, h.ctrl.ctrl,
                                        fail=ValueError('no phase margin left'))
    results = h.set_params(gamma=0.3)
    assert results[0].successful, results[0].reason
    release.set()
    assert h.wait(lambda: any(d[0] == 2 and 'gamma = 0.3 rejected' in d[1]
                              for d in h.diags), 30.0), h.diags
    msg = next(d[1] for d in h.diags if 'gamma = 0.3 rejected' in d[1])
    assert 'no phase margin left' in msg and 'keeping gamma = 0.5' in msg
    assert h.ctrl.ctrl.gamma == 0.5
    assert h.ctrl.get_parameter('gamma').value == 0.5     # set back to the running one
    # a value the cheap check refuses is answered in the callback, no worker
    results = h.set_params(gamma=-1.0)
    assert not results[0].successful and '(-1, 1]' in results[0].reason
    us += rt_loop(h, r, ff, 200, N, plant)
    assert h.ctrl.gamma_switches == []
    expected = offline_loop(offline_controller(), r, ff, 0, N, make_plant(r[0]))
    assert us == expected
