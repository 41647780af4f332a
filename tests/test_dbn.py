"""KeyframeDBN: equals a Gaussian HMM over the joint state; EM properties; bad input."""

from __future__ import annotations

import itertools

import numpy as np
import pytest
from hmmlearn.hmm import GaussianHMM
from scipy.linalg import block_diag

from learners import quaternion as quat
from learners.dbn import PARAM_NAMES, DemoError, KeyframeDBN, forward_filter, full_covars


def random_dbn(
    rng: np.random.Generator, l_a: int = 3, l_g: int = 2, d: int = 3, tau: float | None = 0.2,
    spread: float = 1.0, noise: float = 0.1, covariance_type: str = "full",
) -> KeyframeDBN:
    """A random fitted-looking DBN (constant terminal when ``tau`` is given)."""
    def cov(n: int, dim: int, scale: float) -> np.ndarray:
        a = rng.normal(size=(n, dim, dim)) * scale
        c = a @ a.transpose(0, 2, 1) + scale**2 * np.eye(dim)
        return c if covariance_type == "full" else np.diagonal(c, axis1=1, axis2=2).copy()

    # orientations within a cone, as in a task (the hemisphere rule needs < 90 deg spread)
    q = quat.normalize(np.array([0.0, 1.0, 0.0, 0.0]) + 0.4 * rng.normal(size=(l_a, 4)))
    means_a = np.hstack([rng.normal(0, spread, (l_a, 3)), quat.align_hemisphere(q, q[0])])
    term = np.full((l_a, l_g), tau) if tau is not None else rng.uniform(0.1, 0.6, (l_a, l_g))
    params = {
        "startprob_action_": rng.dirichlet(np.ones(l_a)),
        "startprob_goal_": rng.dirichlet(np.ones(l_g)),
        "transmat_action_": rng.dirichlet(np.ones(l_a), size=(l_a, l_g)),
        "transmat_goal_": rng.dirichlet(np.ones(l_g), size=(l_a, l_g)),
        "means_action_": means_a,
        "covars_action_": cov(l_a, 7, noise),
        "means_goal_": rng.normal(0, spread, (l_g, d)),
        "covars_goal_": cov(l_g, d, 3 * noise),
        "terminal_": term,
        "goal_occupancy_": np.ones((l_a, l_g)),
        "quat_reference_": q[0],
        "covariance_type": covariance_type,
        "reg_covar": 1e-4,
    }
    return KeyframeDBN.from_arrays(params)


def joint_hmm(model: KeyframeDBN) -> GaussianHMM:
    """The equivalent GaussianHMM over z = (a, g) (docs/algorithms.md §2.3)."""
    l_a, l_g = model.n_action_states_, model.n_goal_states_
    hmm = GaussianHMM(n_components=l_a * l_g, covariance_type="full", init_params="",
                      params="")
    hmm.startprob_ = model.joint_startprob()
    hmm.transmat_ = model.joint_transmat()
    pairs = list(itertools.product(range(l_a), range(l_g)))
    hmm.means_ = np.array([np.r_[model.means_action_[a], model.means_goal_[g]] for a, g in pairs])
    ca = full_covars(model.covars_action_, model.covariance_type)
    cg = full_covars(model.covars_goal_, model.covariance_type)
    hmm.covars_ = np.array([block_diag(ca[a], cg[g]) for a, g in pairs])
    return hmm


def random_data(model: KeyframeDBN, rng: np.random.Generator, lengths: list[int]):
    return [model.sample(n_keyframes=m, random_state=rng)[:2] for m in lengths]


@pytest.mark.parametrize(("seed", "cov"), [(0, "full"), (1, "full"), (2, "diag")])
def test_equals_joint_gaussian_hmm(seed, cov):
    rng = np.random.default_rng(seed)
    tau = 0.25
    model = random_dbn(rng, l_a=3, l_g=2, d=3, tau=tau, covariance_type=cov)
    hmm = joint_hmm(model)
    demos = random_data(model, rng, [4, 2, 6])
    for x, y in demos:
        obs = np.hstack([model.align_actions(x), y])
        m = len(x)
        term = (m - 1) * np.log(1 - tau) + np.log(tau)
        assert model.score([(x, y)]) == pytest.approx(hmm.score(obs) + term, rel=1e-9)
        lp, a, g = model.decode(x, y)
        hlp, hpath = hmm.decode(obs, algorithm="viterbi")
        assert lp == pytest.approx(hlp + term, rel=1e-9)
        np.testing.assert_array_equal(a * model.n_goal_states_ + g, hpath)
        post = model.predict_proba(x, y)
        np.testing.assert_allclose(post.joint.reshape(m, -1), hmm.predict_proba(obs), atol=1e-9)
        np.testing.assert_allclose(post.action.sum(axis=1), 1.0)
    obs = np.vstack([np.hstack([model.align_actions(x), y]) for x, y in demos])
    total_term = sum((len(x) - 1) * np.log(1 - tau) + np.log(tau) for x, _ in demos)
    hmm_total = hmm.score(obs, lengths=[len(x) for x, _ in demos]) + total_term
    assert model.score(demos) == pytest.approx(hmm_total, rel=1e-9)


def _sampled_demos(truth: KeyframeDBN, n: int, seed: int):
    rng = np.random.default_rng(seed)
    return [truth.sample(n_keyframes=int(rng.integers(4, 8)), random_state=rng)[:2]
            for _ in range(n)]


@pytest.mark.parametrize("cov", ["full", "diag"])
def test_em_never_lowers_log_likelihood(cov):
    truth = random_dbn(np.random.default_rng(5), l_a=4, l_g=3, d=4, tau=None)
    demos = _sampled_demos(truth, 8, 6)
    model = KeyframeDBN(n_goal_states=3, covariance_type=cov, n_iter=40, tol=-np.inf,
                        random_state=0).fit(demos)
    h = np.array(model.monitor_.history)
    assert len(h) == 40
    assert np.all(np.diff(h) >= -1e-6 * np.abs(h[1:]))
    assert model.log_likelihood_ >= h[-1] - 1e-6 * abs(h[-1])
    assert model.score(demos) == pytest.approx(model.log_likelihood_)


def test_em_recovers_emission_means_up_to_permutation():
    rng = np.random.default_rng(11)
    truth = random_dbn(rng, l_a=3, l_g=2, d=3, tau=0.15, spread=2.0, noise=0.02)
    demos = _sampled_demos(truth, 30, 12)
    model = KeyframeDBN(n_action_states=3, n_goal_states=2, random_state=0).fit(demos)
    true_a = model.align_actions(truth.means_action_)
    for fitted, true in [(model.means_action_, true_a),
                         (model.means_goal_, truth.means_goal_)]:
        dist = np.linalg.norm(fitted[:, None] - true[None], axis=2)
        perm = min(itertools.permutations(range(len(true))),
                   key=lambda p: dist[np.arange(len(true)), p].sum())
        assert dist[np.arange(len(true)), perm].max() < 0.05


def _keyframe_demos(n: int, seed: int, m: int = 5, d: int = 4):
    """Demos that visit m fixed poses in order while the object goes through 2 stages."""
    rng = np.random.default_rng(seed)
    poses = np.hstack([np.linspace([0, 0, 0.3], [0.4, 0.1, 0.1], m),
                       np.tile([1.0, 0, 0, 0], (m, 1))])
    stage = np.r_[np.zeros(m // 2), np.ones(m - m // 2)]
    demos = []
    for _ in range(n):
        x = poses + rng.normal(0, 0.01, poses.shape)
        x[:, 3:] = quat.normalize(x[:, 3:]) * rng.choice([-1, 1], (m, 1))  # sign flips
        y = stage[:, None] * np.ones(d) + rng.normal(0, 0.05, (m, d))
        demos.append((x, y))
    return demos, poses


def test_fit_with_two_demos_and_generate():
    demos, poses = _keyframe_demos(2, 0)
    model = KeyframeDBN(n_goal_states=2, random_state=0).fit(demos)
    assert model.n_action_states_ == 5
    assert np.isfinite(model.log_likelihood_)
    assert np.all(np.linalg.eigvalsh(model.covars_action_) > 0)
    traj = model.generate_trajectory(random_state=3)
    assert traj.valid
    assert traj.poses.shape == (len(traj.action_states), 7)
    np.testing.assert_allclose(np.linalg.norm(traj.poses[:, 3:], axis=1), 1.0)
    assert len(set(traj.action_states.tolist())) == len(traj.action_states)
    np.testing.assert_allclose(traj.poses[:, :3], poses[:, :3], atol=0.03)
    again = model.generate_trajectory(random_state=3)
    np.testing.assert_array_equal(traj.poses, again.poses)
    np.testing.assert_array_equal(traj.goal_states, again.goal_states)


def test_fitted_attribute_shapes_and_auto_goal_states():
    demos, _ = _keyframe_demos(6, 1)
    model = KeyframeDBN(random_state=0).fit(demos)
    l_a, l_g = model.n_action_states_, model.n_goal_states_
    assert l_g in model.bic_ and min(model.bic_, key=model.bic_.get) == l_g
    assert model.transmat_action_.shape == (l_a, l_g, l_a)
    assert model.transmat_goal_.shape == (l_a, l_g, l_g)
    assert model.terminal_.shape == (l_a, l_g)
    np.testing.assert_allclose(model.transmat_action_.sum(axis=2), 1.0)
    np.testing.assert_allclose(model.transmat_goal_.sum(axis=2), 1.0)
    np.testing.assert_allclose(model.goal_transmat().sum(axis=1), 1.0)
    beliefs = model.filter_goal(demos[0][1])
    np.testing.assert_allclose(beliefs.sum(axis=1), 1.0)
    assert model.goal_occupancy_.sum() == pytest.approx(sum(len(x) for x, _ in demos))


def test_same_seed_same_model():
    demos, _ = _keyframe_demos(4, 2)
    a = KeyframeDBN(n_goal_states=2, random_state=7).fit(demos)
    b = KeyframeDBN(n_goal_states=2, random_state=7).fit(demos)
    np.testing.assert_array_equal(a.means_action_, b.means_action_)
    assert a.log_likelihood_ == b.log_likelihood_


def test_arrays_round_trip_and_set_action_mean():
    demos, _ = _keyframe_demos(3, 3)
    model = KeyframeDBN(n_goal_states=2, random_state=0).fit(demos)
    params = model.get_params_arrays()
    assert set(PARAM_NAMES) <= set(params)
    clone = KeyframeDBN.from_arrays(params)
    assert clone.score(demos) == pytest.approx(model.score(demos), rel=1e-12)
    new = np.array([0.1, 0.2, 0.3, 0.0, 0.0, 0.0, -2.0])
    clone.set_action_mean(1, new)
    q = clone.means_action_[1, 3:]
    assert np.linalg.norm(q) == pytest.approx(1.0)
    assert q @ clone.quat_reference_ >= 0
    assert not np.allclose(clone.means_action_[1], model.means_action_[1])
    with pytest.raises(ValueError, match="action state"):
        clone.set_action_mean(99, new)


def test_bad_input_names_the_demo():
    demos, _ = _keyframe_demos(3, 4)
    model = KeyframeDBN(n_goal_states=2)
    with pytest.raises(ValueError, match="empty"):
        model.fit([])
    one = [demos[0], (demos[1][0][:1], demos[1][1][:1]), demos[2]]
    with pytest.raises(DemoError, match="demo 1: has 1 keyframe") as err:
        model.fit(one)
    assert err.value.index == 1
    mixed = [demos[0], demos[1], (demos[2][0], demos[2][1][:, :2])]
    with pytest.raises(DemoError, match="demo 2: has 2 goal features but 4") as err:
        model.fit(mixed)
    assert err.value.index == 2
    with pytest.raises(DemoError, match=r"shape \(n_keyframes, 7\)"):
        model.fit([(demos[0][0][:, :6], demos[0][1])])
    with pytest.raises(ValueError, match="covariance_type"):
        KeyframeDBN(covariance_type="spherical").fit(demos)


def test_auto_goal_states_finds_the_object_stages():
    rng = np.random.default_rng(8)
    centres = rng.normal(0, 1, (4, 4))
    stage = np.array([0, 0, 1, 2, 3, 3])
    demos = []
    for _ in range(6):
        x, _ = _keyframe_demos(1, int(rng.integers(1000)), m=6)[0][0]
        demos.append((x, centres[stage] + rng.normal(0, 0.05, (6, 4))))
    model = KeyframeDBN(random_state=0).fit(demos)
    assert model.n_goal_states_ == 4
    _, _, goal = model.decode(*demos[0])
    # goal states follow the stages: same stage, same state; new stage, new state
    assert len(set(zip(stage.tolist(), goal.tolist(), strict=True))) == 4


def test_inference_accepts_a_single_keyframe():
    demos, _ = _keyframe_demos(3, 9)
    model = KeyframeDBN(n_goal_states=2, random_state=0).fit(demos)
    x, y = demos[0][0][:1], demos[0][1][:1]
    lp, a, g = model.decode(x, y)
    assert a.shape == g.shape == (1,) and np.isfinite(lp)
    post = model.predict_proba(x, y)
    np.testing.assert_allclose(post.joint.sum(), 1.0)
    assert np.isfinite(model.score([(x, y)]))
    with pytest.raises(DemoError, match="demo 0: has 2 goal features but 4"):
        model.decode(demos[0][0], demos[0][1][:, :2])


def test_goal_filter_equals_hmm_posterior_at_the_last_step():
    rng = np.random.default_rng(21)
    model = random_dbn(rng, l_a=3, l_g=3, d=2)
    model.goal_occupancy_ = rng.uniform(0.1, 2.0, (3, 3))
    p_g = model.goal_transmat()
    hmm = GaussianHMM(n_components=3, covariance_type="full", init_params="", params="")
    hmm.startprob_, hmm.transmat_ = model.startprob_goal_, p_g
    hmm.means_, hmm.covars_ = model.means_goal_, model.covars_goal_
    y = model.sample(n_keyframes=6, random_state=rng)[1]
    beliefs = model.filter_goal(y)
    for t in range(1, len(y) + 1):
        np.testing.assert_allclose(beliefs[t - 1], hmm.predict_proba(y[:t])[-1], atol=1e-10)



def test_forward_filter_continues_the_goal_filter_from_its_first_belief():
    rng = np.random.default_rng(22)
    model = random_dbn(rng, l_a=3, l_g=3, d=2)
    model.goal_occupancy_ = rng.uniform(0.1, 2.0, (3, 3))
    y = model.sample(n_keyframes=6, random_state=rng)[1]
    beliefs = model.filter_goal(y)
    # GoalFilter corrects the start probabilities with y_1; forward_filter predicts from
    # its prior first, so started from b_1 it gives b_2..b_m
    rest = forward_filter(model.goal_log_likelihood(y[1:]), model.goal_transmat(), beliefs[0])
    np.testing.assert_allclose(rest, beliefs[1:], atol=1e-12)

def test_generated_path_is_the_most_probable_without_revisits():
    rng = np.random.default_rng(30)
    model = random_dbn(rng, l_a=3, l_g=2, d=2, tau=None)
    l_g = model.n_goal_states_
    pi, a, tau = model.joint_startprob(), model.joint_transmat(), model.terminal_.reshape(-1)
    best, best_p = None, -1.0
    for m in (1, 2, 3):
        for path in itertools.product(range(pi.size), repeat=m):
            if len({z // l_g for z in path}) < m:
                continue
            p = pi[path[0]] * tau[path[-1]]
            for z0, z1 in itertools.pairwise(path):
                p *= (1 - tau[z0]) * a[z0, z1]
            if p > best_p:
                best, best_p = path, p
    traj = model.generate_trajectory(random_state=0)
    assert traj.valid
    np.testing.assert_array_equal(traj.action_states * l_g + traj.goal_states, best)
    assert traj.log_prob == pytest.approx(np.log(best_p))
