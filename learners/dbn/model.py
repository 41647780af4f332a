"""KeyframeDBN: two coupled hidden chains (action, goal) learned by EM (docs/algorithms.md §2).

Joint state index: z = a * l_G + g, for a in [0, l_A), g in [0, l_G). Multiple
sequences are given as a list of ``(X, Y)`` pairs, X of shape (m_i, 7) (position,
quaternion x, y, z, w in the object frame), Y of shape (m_i, d) (goal features).
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Literal

import numpy as np
from sklearn.base import BaseEstimator
from sklearn.utils.validation import check_is_fitted
from threadpoolctl import threadpool_limits

from learners import quaternion as quat
from learners.dbn import _gaussian as gauss
from learners.dbn import _kernels as k
from learners.dbn._generate import first_occurrences, sample_paths, select_path
from learners.dbn._init import (
    count_params,
    mixture_labels,
    select_goal_states,
    temporal_labels,
    time_order,
)
from learners.dbn._structs import ConvergenceMonitor, Posteriors, SequenceBatch, Trajectory
from learners.dbn._validate import ACTION_DIM, check_demos, check_sequence
from learners.dbn.goal_filter import GoalFilter

Demo = tuple[np.ndarray, np.ndarray]

#: Names of the fitted arrays, as saved by ``get_params_arrays``.
PARAM_NAMES = (
    "startprob_action_", "startprob_goal_", "transmat_action_", "transmat_goal_",
    "means_action_", "covars_action_", "means_goal_", "covars_goal_", "terminal_",
    "goal_occupancy_", "quat_reference_",
)


class KeyframeDBN(BaseEstimator):
    """Two-chain keyframe DBN (action chain a, goal chain g), a scikit-learn estimator.

    ``__init__`` only stores the hyper-parameters (``get_params``, ``set_params`` and
    ``sklearn.base.clone`` work as for any estimator); they are checked by :meth:`fit`.
    Fitted attributes end with ``_``. Every method that needs a fitted model raises
    ``sklearn.exceptions.NotFittedError`` before :meth:`fit` (or :meth:`from_arrays`).
    Unlike most estimators, ``X`` is a list of demonstrations, not one array, so
    scikit-learn's model selection (``cross_val_score``, ``GridSearchCV``) splits demos::

        from sklearn.model_selection import cross_val_score
        cross_val_score(KeyframeDBN(n_goal_states=2, random_state=0), demos, cv=3)

    Parameters
    ----------
    n_action_states : int or None
        l_A; None takes the largest number of keyframes in a demonstration.
    n_goal_states : int or "auto"
        l_G; "auto" picks the lowest BIC of a Gaussian mixture on the pooled goal
        observations over ``goal_state_range`` (see ``_init.select_goal_states``).
    covariance_type : "full" or "diag"
    reg_covar : float
        Added to every covariance's diagonal (m^2 for positions; the goal features
        share it). A state may see only ~5 points in 7 or 8 dimensions.
    n_init : int
        Gaussian-mixture restarts for the initialisation (best kept).
    n_iter : int
        Maximum EM iterations.
    tol : float
        EM stops when the log-likelihood gains less than this.
    pseudo_count : float
        Dirichlet pseudo-count added to prior, transition and terminal counts.
    goal_state_range : tuple of int
        Inclusive (low, high) range searched when ``n_goal_states="auto"``.
    random_state : int, np.random.Generator or None
    """

    def __init__(
        self,
        *,
        n_action_states: int | None = None,
        n_goal_states: int | Literal["auto"] = "auto",
        covariance_type: Literal["full", "diag"] = "full",
        reg_covar: float = 1e-4,
        n_init: int = 10,
        n_iter: int = 100,
        tol: float = 1e-3,
        pseudo_count: float = 1e-2,
        goal_state_range: tuple[int, int] = (2, 6),
        random_state: int | np.random.Generator | None = None,
    ) -> None:
        self.n_action_states = n_action_states
        self.n_goal_states = n_goal_states
        self.covariance_type = covariance_type
        self.reg_covar = reg_covar
        self.n_init = n_init
        self.n_iter = n_iter
        self.tol = tol
        self.pseudo_count = pseudo_count
        self.goal_state_range = goal_state_range
        self.random_state = random_state

    def __sklearn_is_fitted__(self) -> bool:
        """True once :meth:`fit` has finished (or the model came from :meth:`from_arrays`)."""
        return hasattr(self, "goal_occupancy_")

    # ------------------------------------------------------------------ fitting
    def fit(self, demos: Sequence[Demo], y: None = None) -> KeyframeDBN:
        """Learn the DBN from demonstrations by EM.

        Parameters
        ----------
        demos : list of (X, Y), X of shape (m_i, 7), Y of shape (m_i, d), m_i >= 2
        y : None
            Ignored (scikit-learn's unsupervised ``fit(X, y=None)`` convention).

        Returns
        -------
        self

        Raises
        ------
        ValueError
            Empty list or bad hyper-parameters; ``DemoError`` (a ValueError whose
            ``index`` names the demo) for a bad demonstration.
        """
        xs, ys = check_demos(demos)
        self._check_hyper()
        # tiny matrices: BLAS threads only add overhead (6x slower on a busy 2-core box)
        with threadpool_limits(limits=1):
            return self._fit(xs, ys)

    def _fit(self, xs: list[np.ndarray], ys: list[np.ndarray]) -> KeyframeDBN:
        """Choose l_A and l_G, initialise twice, run EM, keep the better run."""
        self.quat_reference_ = quat.average(np.concatenate(xs)[:, 3:])
        batch = SequenceBatch([self._align(x) for x in xs], ys)
        n_obs = len(batch.x)
        l_a = self.n_action_states or int(batch.lengths.max())
        if l_a > n_obs:
            raise ValueError(f"n_action_states={l_a} exceeds the {n_obs} keyframes given")
        rng = np.random.default_rng(self.random_state)
        act = mixture_labels(batch.x, l_a, self.covariance_type, self.reg_covar, self.n_init,
                             int(rng.integers(2**31)))
        goal_seed = int(rng.integers(2**31))
        if self.n_goal_states == "auto":
            lo, hi = self.goal_state_range
            cands = [g for g in range(lo, hi + 1) if g <= max(1, n_obs // 2)] or [1]
        else:
            cands = [int(self.n_goal_states)]
            if cands[0] > n_obs:
                raise ValueError(f"n_goal_states={cands[0]} exceeds the {n_obs} keyframes given")
        _, bic, goal = select_goal_states(batch.y, cands, self.covariance_type,
                                          self.reg_covar, self.n_init, goal_seed)
        self.bic_ = bic if self.n_goal_states == "auto" else {}
        temporal = temporal_labels(batch.x, batch.rel_time, l_a, self.covariance_type,
                                   self.reg_covar)
        runs = [self._fit_one(batch, init, goal) for init in (temporal, act)]
        # keep the EM run with the higher log-likelihood (first on ties)
        params, self.monitor_ = max(runs, key=lambda r: r[1].history[-1])
        self._set_arrays(params)
        stats, ll = self._estep(batch)
        self.goal_occupancy_ = stats["occupancy"].reshape(self.n_action_states_, -1)
        self.log_likelihood_ = ll
        return self

    def _check_hyper(self) -> None:
        if self.covariance_type not in gauss.COVARIANCE_TYPES:
            raise ValueError(
                f"covariance_type must be one of {sorted(gauss.COVARIANCE_TYPES)} "
                f"(got {self.covariance_type!r})"
            )
        if not (self.n_goal_states == "auto" or int(self.n_goal_states) >= 1):
            raise ValueError(f"n_goal_states must be 'auto' or >= 1 (got {self.n_goal_states!r})")
        if self.reg_covar < 0 or self.pseudo_count <= 0:
            raise ValueError("reg_covar must be >= 0 and pseudo_count > 0")

    def _fit_one(
        self, batch: SequenceBatch, act: tuple, goal: tuple
    ) -> tuple[dict[str, np.ndarray], ConvergenceMonitor]:
        """Initialise from the action and goal mixtures, then run EM."""
        means_a, covars_a, a_lab, _ = act
        means_g, covars_g, g_lab, _ = goal
        l_g = len(means_g)
        oa = time_order(a_lab, batch.rel_time, len(means_a))
        og = time_order(g_lab, batch.rel_time, l_g)
        a_lab, g_lab = np.argsort(oa)[a_lab], np.argsort(og)[g_lab]
        split = np.cumsum(batch.lengths)[:-1]
        params = count_params(np.split(a_lab, split), np.split(g_lab, split), len(means_a),
                              l_g, self.pseudo_count)
        params.update(means_action=means_a[oa], covars_action=covars_a[oa],
                      means_goal=means_g[og], covars_goal=covars_g[og])
        self._set_arrays(params)
        monitor = ConvergenceMonitor(self.tol, self.n_iter)
        while True:
            stats, ll = self._estep(batch)
            if monitor.report(ll):
                break
            self._mstep(stats, batch)
        return self._get_arrays(), monitor

    def _estep(self, batch: SequenceBatch) -> tuple[dict[str, np.ndarray], float]:
        """Forward-backward on the joint chain; returns sufficient statistics and log P.

        Uses the scaled kernel, falling back to log space if a scale underflows.
        """
        log_start, log_trans, log_end = self._log_joint()
        lfp = batch.padded(self._log_frameprob(batch.x, batch.y))
        fast = k.forward_backward_scaled(log_start, log_trans, log_end, lfp, batch.lengths)
        if fast is None:
            alpha, log_prob = k.forward(log_start, log_trans, log_end, lfp, batch.lengths)
            beta = k.backward(log_trans, log_end, lfp, batch.lengths)
            gamma = k.posteriors(alpha, beta, log_prob, batch.lengths)
            xi = k.xi_sum(alpha, beta, log_trans, lfp, log_prob, batch.lengths)
        else:
            gamma, xi, log_prob = fast
        n = len(batch.lengths)
        flat = gamma.reshape(n * batch.t_max, -1)[batch.flat]
        stats = {
            "start": gamma[:, 0].sum(axis=0),
            "end": gamma[np.arange(n), batch.lengths - 1].sum(axis=0),
            "occupancy": flat.sum(axis=0),
            "gamma": flat,
            "xi": xi,
        }
        return stats, float(log_prob.sum())

    def _mstep(self, stats: dict[str, np.ndarray], batch: SequenceBatch) -> None:
        """Closed-form M-step of docs/algorithms.md §2.4, with pseudo-counts."""
        l_a, l_g, pc = self.n_action_states_, self.n_goal_states_, self.pseudo_count
        xi = stats["xi"].reshape(l_a, l_g, l_a, l_g)
        ta = xi.sum(axis=3) + pc
        tg = xi.sum(axis=2) + pc
        start = stats["start"].reshape(l_a, l_g)
        pa, pg = start.sum(axis=1) + pc, start.sum(axis=0) + pc
        self.startprob_action_, self.startprob_goal_ = pa / pa.sum(), pg / pg.sum()
        self.transmat_action_ = ta / ta.sum(axis=2, keepdims=True)
        self.transmat_goal_ = tg / tg.sum(axis=2, keepdims=True)
        occ = stats["occupancy"].reshape(l_a, l_g)
        # Beta prior with the mean end rate (sequences per keyframe): an unvisited joint
        # state ends as often as an average one, not with probability 1/2
        rate = len(batch.lengths) / batch.lengths.sum()
        self.terminal_ = (stats["end"].reshape(l_a, l_g) + 2 * pc * rate) / (occ + 2 * pc)
        gamma = stats["gamma"].reshape(-1, l_a, l_g)
        self.means_action_, self.covars_action_ = gauss.weighted_fit(
            batch.x, gamma.sum(axis=2), self.covariance_type, self.reg_covar,
            self.means_action_, self.covars_action_)
        self.means_goal_, self.covars_goal_ = gauss.weighted_fit(
            batch.y, gamma.sum(axis=1), self.covariance_type, self.reg_covar,
            self.means_goal_, self.covars_goal_)

    # ------------------------------------------------------------- parameters
    def _set_arrays(self, p: dict[str, np.ndarray]) -> None:
        """Set fitted arrays from a dict (names with or without the trailing ``_``)."""
        for name, value in p.items():
            setattr(self, name.rstrip("_") + "_", np.array(value, dtype=float))
        self.n_action_states_ = len(self.startprob_action_)
        self.n_goal_states_ = len(self.startprob_goal_)

    def _get_arrays(self) -> dict[str, np.ndarray]:
        """The nine EM-fitted arrays (copies), keyed by attribute name."""
        return {n: np.array(getattr(self, n)) for n in PARAM_NAMES[:9]}

    def n_parameters(self) -> int:
        """Number of free parameters (for BIC)."""
        check_is_fitted(self)
        l_a, l_g = self.n_action_states_, self.n_goal_states_
        d = self.means_goal_.shape[1]
        ct = self.covariance_type
        return int(
            (l_a - 1) + (l_g - 1) + l_a * l_g * ((l_a - 1) + (l_g - 1) + 1)
            + l_a * (ACTION_DIM + gauss.n_covariance_params(ACTION_DIM, ct))
            + l_g * (d + gauss.n_covariance_params(d, ct))
        )

    def joint_transmat(self) -> np.ndarray:
        """Row-stochastic A(z, z') = T_a[a,g,a'] T_g[a,g,g'], shape (S, S), S = l_A l_G."""
        check_is_fitted(self)
        return self._joint_transmat()

    def _joint_transmat(self) -> np.ndarray:
        a = self.transmat_action_[:, :, :, None] * self.transmat_goal_[:, :, None, :]
        s = self.n_action_states_ * self.n_goal_states_
        return a.reshape(s, s)

    def joint_startprob(self) -> np.ndarray:
        """pi(z) = pi_a(a) pi_g(g), shape (S,)."""
        check_is_fitted(self)
        return self._joint_startprob()

    def _joint_startprob(self) -> np.ndarray:
        return np.outer(self.startprob_action_, self.startprob_goal_).reshape(-1)

    def _log_joint(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        tau = self.terminal_.reshape(-1)
        log_trans = k.safe_log(self._joint_transmat()) + k.safe_log(1.0 - tau)[:, None]
        return k.safe_log(self._joint_startprob()), log_trans, k.safe_log(tau)

    def _log_frameprob(self, x: np.ndarray, y: np.ndarray) -> np.ndarray:
        """log b(x, y | z), shape (N, S): action and goal log densities added."""
        la = self._action_ll(x)
        lg = self._goal_ll(y)
        return (la[:, :, None] + lg[:, None, :]).reshape(len(x), -1)

    def _align(self, x: np.ndarray) -> np.ndarray:
        x = np.array(x, dtype=float)
        x[:, 3:] = quat.align_hemisphere(x[:, 3:], self.quat_reference_)
        return x

    def align_actions(self, x: np.ndarray) -> np.ndarray:
        """Normalise and hemisphere-align the quaternions of poses (shape (m, 7)) as in fit."""
        check_is_fitted(self)
        return self._align(np.atleast_2d(x))

    def set_action_mean(self, state: int, mean: np.ndarray) -> None:
        """Replace the emission mean of action state ``state`` (docs/algorithms.md §7).

        Parameters
        ----------
        state : int in [0, l_A)
        mean : array of shape (7,); the quaternion is normalised and hemisphere-aligned.
        """
        check_is_fitted(self)
        if not 0 <= state < self.n_action_states_:
            raise ValueError(f"action state must be in [0, {self.n_action_states_}) (got {state})")
        self.means_action_[state] = self._align(np.asarray(mean, dtype=float).reshape(1, 7))[0]

    def get_params_arrays(self) -> dict[str, np.ndarray]:
        """Fitted arrays (names of ``PARAM_NAMES``) plus hyper-parameters, for a skill file.

        Returns
        -------
        dict: each name in PARAM_NAMES -> float array; "covariance_type" -> str;
        "reg_covar", "pseudo_count", "log_likelihood" -> float.
        """
        check_is_fitted(self)
        out: dict = {n: np.array(getattr(self, n), dtype=float) for n in PARAM_NAMES}
        out.update(covariance_type=self.covariance_type, reg_covar=float(self.reg_covar),
                   pseudo_count=float(self.pseudo_count),
                   log_likelihood=float(getattr(self, "log_likelihood_", np.nan)))
        return out

    @classmethod
    def from_arrays(cls, params: dict) -> KeyframeDBN:
        """Rebuild a fitted model from ``get_params_arrays()`` output (no refit)."""
        model = cls(covariance_type=params["covariance_type"],
                    reg_covar=float(params["reg_covar"]),
                    pseudo_count=float(params.get("pseudo_count", 1e-2)))
        model._set_arrays({n: params[n] for n in PARAM_NAMES})
        model.n_goal_states = model.n_goal_states_
        model.n_action_states = model.n_action_states_
        model.log_likelihood_ = float(params.get("log_likelihood", np.nan))
        return model

    # -------------------------------------------------------------- inference
    def _check(self, x: np.ndarray, y: np.ndarray, index: int = 0) -> tuple[np.ndarray, ...]:
        check_is_fitted(self)
        x, y = check_sequence(x, y, index, self.means_goal_.shape[1], min_keyframes=1)
        return self._align(x), y

    def action_log_likelihood(self, x: np.ndarray, aligned: bool = False) -> np.ndarray:
        """log N(x_t; mu_a, S_a), shape (m, l_A), for poses x of shape (m, 7)."""
        check_is_fitted(self)
        return self._action_ll(x if aligned else self._align(np.atleast_2d(x)))

    def _action_ll(self, x: np.ndarray) -> np.ndarray:
        return gauss.log_density(x, self.means_action_, self.covars_action_,
                                 self.covariance_type)

    def goal_log_likelihood(self, y: np.ndarray) -> np.ndarray:
        """log N(y_t; mu_g, S_g), shape (m, l_G), for goal features y of shape (m, d)."""
        check_is_fitted(self)
        return self._goal_ll(y)

    def _goal_ll(self, y: np.ndarray) -> np.ndarray:
        return gauss.log_density(np.atleast_2d(np.asarray(y, dtype=float)), self.means_goal_,
                                 self.covars_goal_, self.covariance_type)

    def score(self, demos: Sequence[Demo], y: None = None) -> float:
        """Total log-likelihood of the demonstrations (terminal term included).

        Parameters
        ----------
        demos : list of (X, Y), X of shape (m_i, 7), Y of shape (m_i, d), m_i >= 1
        y : None
            Ignored (scikit-learn convention).
        """
        check_is_fitted(self)
        xs, ys = check_demos(demos, self.means_goal_.shape[1], min_keyframes=1)
        return self._estep(SequenceBatch([self._align(x) for x in xs], ys))[1]

    def decode(self, x: np.ndarray, y: np.ndarray) -> tuple[float, np.ndarray, np.ndarray]:
        """Viterbi decoding of one sequence.

        Parameters
        ----------
        x : array of shape (m, 7)
        y : array of shape (m, d)

        Returns
        -------
        log_prob : float, log P(O, best path)
        action_states : int array of shape (m,)
        goal_states : int array of shape (m,)
        """
        x, y = self._check(x, y)
        lp, path = k.viterbi(*self._log_joint(), self._log_frameprob(x, y))
        return lp, path // self.n_goal_states_, path % self.n_goal_states_

    def predict_proba(self, x: np.ndarray, y: np.ndarray) -> Posteriors:
        """Posteriors of one sequence (x (m, 7), y (m, d)) over joint, action and goal states."""
        x, y = self._check(x, y)
        batch = SequenceBatch([x], [y])
        log_start, log_trans, log_end = self._log_joint()
        lfp = batch.padded(self._log_frameprob(x, y))
        alpha, lp = k.forward(log_start, log_trans, log_end, lfp, batch.lengths)
        beta = k.backward(log_trans, log_end, lfp, batch.lengths)
        joint = k.posteriors(alpha, beta, lp, batch.lengths)[0]
        joint = joint.reshape(len(x), self.n_action_states_, self.n_goal_states_)
        return Posteriors(joint, joint.sum(axis=2), joint.sum(axis=1))

    # -------------------------------------------------------------- goal chain
    def goal_transmat(self) -> np.ndarray:
        """P_g(g -> g') = sum_a w(a|g) T_g[a, g, g'] with w from ``goal_occupancy_``.

        The goal filter's chain (docs/algorithms.md §2.7); the reward's chain (§4)
        also makes termination absorbing.

        Returns
        -------
        array of shape (l_G, l_G), row-stochastic.
        """
        check_is_fitted(self)
        occ = self.goal_occupancy_ + 1e-12
        w = occ / occ.sum(axis=0, keepdims=True)  # (l_A, l_G): w(a | g)
        p = np.einsum("ag,agh->gh", w, self.transmat_goal_)
        return p / p.sum(axis=1, keepdims=True)

    def filter_goal(
        self,
        y: np.ndarray,
        transmat: np.ndarray | None = None,
        startprob: np.ndarray | None = None,
    ) -> np.ndarray:
        """Forward-filtered goal beliefs b_t(g) = p(g_t | y_1..t) over a stream.

        Parameters
        ----------
        y : array of shape (n, d)
        transmat : array of shape (l_G, l_G), default ``goal_transmat()``
        startprob : array of shape (l_G,), default ``startprob_goal_``

        Returns
        -------
        array of shape (n, l_G), rows summing to one.
        """
        check_is_fitted(self)
        f = GoalFilter(self, transmat, startprob)
        return np.stack([f.update(row) for row in np.atleast_2d(y)])

    # ------------------------------------------------------------- generation
    def sample(
        self,
        n_keyframes: int | None = None,
        random_state: int | np.random.Generator | None = None,
        max_keyframes: int = 100,
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """Draw one sequence from the generative story.

        Parameters
        ----------
        n_keyframes : int or None
            Fixed length (terminal probabilities ignored); None: stop by tau, capped at
            ``max_keyframes``.
        random_state : seed or Generator

        Returns
        -------
        x : array of shape (m, 7), raw Gaussian draws (quaternions not normalised)
        y : array of shape (m, d)
        action_states, goal_states : int arrays of shape (m,)
        """
        check_is_fitted(self)
        rng = np.random.default_rng(random_state)
        tau = np.zeros(self.terminal_.size) if n_keyframes else self.terminal_.reshape(-1)
        length = n_keyframes or max_keyframes
        paths, lengths, _ = sample_paths(self._joint_startprob(), self._joint_transmat(), tau, 1,
                                         length, rng)
        z = paths[0, : lengths[0]]
        a, g = z // self.n_goal_states_, z % self.n_goal_states_
        ca = gauss.full_covars(self.covars_action_, self.covariance_type)
        cg = gauss.full_covars(self.covars_goal_, self.covariance_type)
        x = np.stack([rng.multivariate_normal(self.means_action_[i], ca[i]) for i in a])
        y = np.stack([rng.multivariate_normal(self.means_goal_[j], cg[j]) for j in g])
        return x, y, a, g

    def generate_trajectory(
        self, random_state: int | np.random.Generator | None = None, n_paths: int = 2000,
        final_states: np.ndarray | None = None,
    ) -> Trajectory:
        """Keyframe trajectory: most probable sampled path that never revisits an action state.

        docs/algorithms.md §3: sample ``n_paths`` joint paths, drop those revisiting an
        action state, keep the most probable (first one on ties). If none is valid,
        the most probable ended path is used with repeated action states removed, and
        ``valid`` is False. Deterministic for a seed. With ``final_states`` (int array of
        goal states) the path must end in one of them when a sampled valid path does
        (docs/algorithms.md §11).

        Returns
        -------
        Trajectory
        """
        check_is_fitted(self)
        rng = np.random.default_rng(random_state)
        l_g = self.n_goal_states_
        paths, lengths, lp = sample_paths(
            self._joint_startprob(), self._joint_transmat(), self.terminal_.reshape(-1), n_paths,
            self.n_action_states_ + 1, rng)
        best, valid, _ = select_path(paths, lengths, lp, l_g, final_states)
        z = paths[best, : lengths[best]]
        if not valid:
            z = z[first_occurrences(z // l_g)]
        a, g = z // l_g, z % l_g
        return Trajectory(quat.normalize_poses(self.means_action_[a]), a, g, float(lp[best]),
                          valid)


__all__ = ["ConvergenceMonitor", "GoalFilter", "KeyframeDBN", "Posteriors", "Trajectory"]
