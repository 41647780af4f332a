"""KeyframeDBN as a scikit-learn estimator: params, clone, repr, NotFittedError, checks.

scikit-learn's own checks that apply to an estimator fitted on a list of demonstrations
run as they are (``SKLEARN_CHECKS``). The others build X arrays with make_blobs and the
like, which are not demonstrations (``fit`` takes a list of (X, Y) pairs); their intent
(fit returns self, fit does not change parameters, refit is idempotent, fit and score
take y=None, check_is_fitted after fit) is tested below on real demonstrations.
check_estimators_pickle does not apply: kflog saves models as JSON, never pickle.
"""

from __future__ import annotations

import numpy as np
import pytest
from sklearn.base import clone
from sklearn.exceptions import NotFittedError
from sklearn.model_selection import GridSearchCV, cross_val_score
from sklearn.utils import estimator_checks as checks
from sklearn.utils.validation import check_is_fitted

from learners import quaternion as quat
from learners.dbn import GoalFilter, KeyframeDBN

SKLEARN_CHECKS = [
    "check_estimator_cloneable",
    "check_estimator_repr",
    "check_no_attributes_set_in_init",
    "check_parameters_default_constructible",
    "check_get_params_invariance",
    "check_set_params",
    "check_do_not_raise_errors_in_init_or_set_params",
    "check_estimator_tags_renamed",
    "check_valid_tag_types",
    "check_mixin_order",
]


def _demos(n: int, seed: int, m: int = 5, d: int = 3) -> list[tuple[np.ndarray, np.ndarray]]:
    """Demos through m fixed poses while the goal features go through 2 stages."""
    rng = np.random.default_rng(seed)
    poses = np.hstack([np.linspace([0, 0, 0.3], [0.4, 0.1, 0.1], m),
                       np.tile([1.0, 0, 0, 0], (m, 1))])
    stage = np.r_[np.zeros(m // 2), np.ones(m - m // 2)]
    out = []
    for _ in range(n):
        x = poses + rng.normal(0, 0.01, poses.shape)
        x[:, 3:] = quat.normalize(x[:, 3:])
        out.append((x, stage[:, None] * np.ones(d) + rng.normal(0, 0.05, (m, d))))
    return out


@pytest.mark.parametrize("check", SKLEARN_CHECKS)
@pytest.mark.parametrize("est", [KeyframeDBN(), KeyframeDBN(n_goal_states=3, random_state=4,
                                                            covariance_type="diag")])
def test_sklearn_estimator_checks(check, est):
    getattr(checks, check)("KeyframeDBN", est)


def test_params_clone_and_repr():
    est = KeyframeDBN(n_goal_states=2, n_iter=7, random_state=3)
    params = est.get_params()
    assert params["n_goal_states"] == 2 and params["n_iter"] == 7
    assert set(params) == {"n_action_states", "n_goal_states", "covariance_type", "reg_covar",
                           "n_init", "n_iter", "tol", "pseudo_count", "goal_state_range",
                           "random_state"}
    assert repr(est) == "KeyframeDBN(n_goal_states=2, n_iter=7, random_state=3)"
    assert repr(KeyframeDBN()) == "KeyframeDBN()"
    assert est.set_params(tol=0.5) is est and est.tol == 0.5
    with pytest.raises(ValueError, match="Invalid parameter 'n_states'"):
        est.set_params(n_states=3)
    twin = clone(est)
    assert twin is not est and twin.get_params() == est.get_params()


def test_every_method_needs_a_fitted_model():
    demos = _demos(2, 0)
    x, y = demos[0]
    est = KeyframeDBN(n_goal_states=2)
    calls = {
        "score": lambda: est.score(demos),
        "decode": lambda: est.decode(x, y),
        "predict_proba": lambda: est.predict_proba(x, y),
        "action_log_likelihood": lambda: est.action_log_likelihood(x),
        "goal_log_likelihood": lambda: est.goal_log_likelihood(y),
        "goal_transmat": est.goal_transmat,
        "filter_goal": lambda: est.filter_goal(y),
        "sample": lambda: est.sample(3, random_state=0),
        "generate_trajectory": lambda: est.generate_trajectory(random_state=0),
        "joint_transmat": est.joint_transmat,
        "joint_startprob": est.joint_startprob,
        "n_parameters": est.n_parameters,
        "align_actions": lambda: est.align_actions(x),
        "set_action_mean": lambda: est.set_action_mean(0, x[0]),
        "get_params_arrays": est.get_params_arrays,
        "GoalFilter": lambda: GoalFilter(est, transmat=np.eye(2), startprob=np.ones(2) / 2),
    }
    for name, call in calls.items():
        try:
            call()
        except NotFittedError as e:
            assert "KeyframeDBN instance is not fitted" in str(e), name
        else:
            pytest.fail(f"{name} ran on an unfitted model")
    with pytest.raises(NotFittedError):
        check_is_fitted(est)
    est.fit(demos)
    check_is_fitted(est)
    for call in calls.values():
        call()  # none raises once fitted


def test_fit_keeps_params_returns_self_and_is_idempotent():
    demos = _demos(4, 1)
    est = KeyframeDBN(n_goal_states=2, random_state=5)
    before = est.get_params()
    assert est.fit(demos, None) is est
    assert est.get_params() == before  # fitted values go to attributes ending in "_"
    assert est.n_goal_states_ == 2 and est.n_action_states is None and est.n_action_states_ == 5
    first, ll = est.means_action_.copy(), est.log_likelihood_
    est.fit(demos)
    np.testing.assert_array_equal(est.means_action_, first)
    assert est.log_likelihood_ == ll
    assert est.score(demos, None) == pytest.approx(ll, rel=1e-9)


def test_clone_of_a_fitted_model_is_unfitted_and_refits_the_same():
    demos = _demos(4, 2)
    fitted = KeyframeDBN(n_goal_states=2, random_state=1).fit(demos)
    twin = clone(fitted)
    with pytest.raises(NotFittedError):
        twin.score(demos)
    twin.fit(demos)
    np.testing.assert_array_equal(twin.means_goal_, fitted.means_goal_)
    # a model rebuilt from its arrays is fitted, and clones to its own shape
    rebuilt = KeyframeDBN.from_arrays(fitted.get_params_arrays())
    check_is_fitted(rebuilt)
    assert rebuilt.score(demos) == pytest.approx(fitted.score(demos), rel=1e-12)
    assert clone(rebuilt).get_params()["n_action_states"] == fitted.n_action_states_


def test_model_selection_splits_demonstrations():
    demos = _demos(6, 3)
    scores = cross_val_score(KeyframeDBN(n_goal_states=2, random_state=0), demos, cv=3)
    assert scores.shape == (3,) and np.all(np.isfinite(scores))
    # each fold scores the two demos it held out with a model fitted on the other four
    held_out = KeyframeDBN(n_goal_states=2, random_state=0).fit(demos[2:]).score(demos[:2])
    assert scores[0] == pytest.approx(held_out, rel=1e-9)
    # the demos go through two object stages: held-out likelihood picks two goal states
    search = GridSearchCV(KeyframeDBN(random_state=0), {"n_goal_states": [1, 2, 4]}, cv=3)
    search.fit(demos)
    assert search.best_params_ == {"n_goal_states": 2}
    assert search.best_estimator_.n_goal_states_ == 2


def test_bad_hyper_parameters_are_reported_by_fit_not_init():
    est = KeyframeDBN(covariance_type="spherical")  # stored, not checked
    assert est.covariance_type == "spherical"
    with pytest.raises(ValueError, match="covariance_type must be one of"):
        est.fit(_demos(2, 0))
    assert not hasattr(est, "goal_occupancy_")
