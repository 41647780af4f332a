"""Goal features track task progress on real simulated clouds (issue 4 item 1)."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.stats import spearmanr

from kflog.sim import TASK_NAMES, CameraConfig, PandaTaskEnv, get_task
from learners.features import GoalFeatureModel, GridDescriptor


@pytest.mark.parametrize("task", TASK_NAMES)
def test_first_component_is_monotone_in_the_joint(task):
    spec = get_task(task)
    qs = np.linspace(spec.start_q, spec.goal_q, 11)
    enc = GridDescriptor()
    with PandaTaskEnv(task, camera=CameraConfig(width=160, height=120)) as env:
        env.reset(seed=0)
        desc = []
        for q in qs:
            env.set_object_joint(float(q))
            cloud = env.object_cloud()
            assert cloud.dtype == np.float32 and len(cloud) > 200
            desc.append(enc.encode(cloud))
    feats = GoalFeatureModel().fit_transform(np.array(desc))
    assert feats.shape == (len(qs), 8)
    rho = spearmanr(qs, feats[:, 0]).statistic
    assert abs(rho) >= 0.9, f"{task}: Spearman rho {rho:.3f}, PC1 {np.round(feats[:, 0], 2)}"
