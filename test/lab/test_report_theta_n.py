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


"""The experiment report: theta_N beside H_beta on the model and the identified FRF."""
from __future__ import annotations

from cglp_core.design import GAMMAS
from cglp_core.model.frf_data import FRFData
from cglp_core.model.plant import stage_model
from cglp_ros.lab.experiment import design_all, ExperimentPlan
from cglp_ros.lab.report import design_table, theta_n_text
import numpy as np
import pytest

pytestmark = pytest.mark.timeout(600)


def test_all_nineteen_designs_carry_both_verdicts_on_both_plants():
    # a dense FRF of the model stands in for the identified one: the same designs result
    frf = FRFData.from_model(stage_model(), 2 * np.pi * np.geomspace(1.0, 4000.0, 1500),
                             source='model', fs=10e3)
    plan = ExperimentPlan(gammas=tuple(GAMMAS))
    _, rows, _, _ = design_all(plan, plant=frf)
    assert len(rows) == 19
    table = design_table({'designs': rows}).splitlines()
    assert 'H_beta | theta_N model | theta_N identified FRF' in table[0]
    assert len(table) == 2 + 19
    for row, line in zip(rows, table[2:]):
        model, ident = row['theta_n'], row['theta_n_identified']
        assert 'curve' not in model
        if model['applicable']:
            assert model['band']['source'] == 'model' and ident['band']['source'] == 'frf'
            assert ident['band']['f_max_hz'] == pytest.approx(4000.0)
        else:
            assert line.endswith('| not applicable | not applicable |')
        if row['element'] == 'cglp-gfore' and row['gamma'] < 1.0:
            assert model['verdict'] == ident['verdict'] == row['verdict'] == 'certified'
    assert 'On the identified FRF' in theta_n_text({'designs': rows})
