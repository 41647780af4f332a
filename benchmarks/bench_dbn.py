"""EM time per iteration: KeyframeDBN vs hmmlearn's GaussianHMM on the equivalent joint HMM.

docs/algorithms.md §2.3: the DBN is an HMM over z = (a, g) with l_A * l_G states, factorised
transitions and block-diagonal emissions. hmmlearn fits that HMM with its C++
forward-backward; kflog fits the DBN with vectorised log-space numpy kernels. Both
start from the same parameters and run the same number of EM iterations.

Also times the full ``fit`` (mixture initialisation + EM, fixed and "auto" l_G) and
the default point-cloud encoder. Prints markdown tables.

Run: ``.venv/bin/python benchmarks/bench_dbn.py [--repeats 5]``
"""

from __future__ import annotations

import argparse
import itertools
import logging
import sys
import time
import warnings

import numpy as np
from hmmlearn.hmm import GaussianHMM
from scipy.linalg import block_diag
from threadpoolctl import threadpool_limits

from learners import quaternion as quat
from learners.dbn import KeyframeDBN, SequenceBatch
from learners.features import GridDescriptor

N_ITER = 20


def make_demos(n_demos: int, n_keyframes: int, d: int, seed: int):
    """Keyframe-like demos: noisy visits of fixed poses while features move in stages."""
    rng = np.random.default_rng(seed)
    poses = np.hstack([rng.uniform(-0.3, 0.3, (n_keyframes, 3)),
                       quat.normalize([0.0, 1.0, 0.0, 0.0] + 0.2 * rng.normal(size=(n_keyframes,
                                                                                    4)))])
    stages = np.linspace(0, 3, n_keyframes).round()
    centres = rng.normal(0, 1, (4, d))
    demos = []
    for _ in range(n_demos):
        x = poses + rng.normal(0, 0.01, poses.shape)
        x[:, 3:] = quat.normalize(x[:, 3:])
        y = centres[stages.astype(int)] + rng.normal(0, 0.1, (n_keyframes, d))
        demos.append((x, y))
    return demos


def joint_hmm(model: KeyframeDBN) -> GaussianHMM:
    """The GaussianHMM over z = (a, g) equivalent to ``model`` (terminal term aside)."""
    l_a, l_g = model.n_action_states_, model.n_goal_states_
    pairs = list(itertools.product(range(l_a), range(l_g)))
    hmm = GaussianHMM(n_components=l_a * l_g, covariance_type="full", init_params="",
                      params="stmc", n_iter=N_ITER, tol=-np.inf, min_covar=1e-4,
                      means_weight=1e-6, covars_weight=16.0,  # unvisited states stay finite
                      startprob_prior=1.01, transmat_prior=1.01)  # = our pseudo-count 0.01
    hmm.startprob_ = model.joint_startprob()
    hmm.transmat_ = model.joint_transmat()
    hmm.means_ = np.array([np.r_[model.means_action_[a], model.means_goal_[g]] for a, g in pairs])
    hmm.covars_ = np.array([block_diag(model.covars_action_[a], model.covars_goal_[g])
                            for a, g in pairs])
    return hmm


def time_kflog(model: KeyframeDBN, demos) -> float:
    """Seconds per EM iteration (E-step + M-step) of the DBN."""
    batch = SequenceBatch([model.align_actions(x) for x, _ in demos], [y for _, y in demos])
    t0 = time.perf_counter()
    for _ in range(N_ITER):
        stats, _ = model._estep(batch)
        model._mstep(stats, batch)
    return (time.perf_counter() - t0) / N_ITER


def time_hmmlearn(hmm: GaussianHMM, demos, model: KeyframeDBN) -> float:
    """Seconds per EM iteration of hmmlearn on the joint HMM."""
    obs = np.vstack([np.hstack([model.align_actions(x), y]) for x, y in demos])
    lengths = [len(x) for x, _ in demos]
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        t0 = time.perf_counter()
        hmm.fit(obs, lengths)
    return (time.perf_counter() - t0) / N_ITER


def bench_em(n_demos: int, l_a: int, l_g: int, repeats: int) -> tuple[float, float, float]:
    demos = make_demos(n_demos, l_a, 8, seed=n_demos)
    base = KeyframeDBN(n_goal_states=l_g, n_iter=1, random_state=0).fit(demos)
    params = base.get_params_arrays()
    ours, theirs = [], []
    for _ in range(repeats):
        ours.append(time_kflog(KeyframeDBN.from_arrays(params), demos))
        theirs.append(time_hmmlearn(joint_hmm(KeyframeDBN.from_arrays(params)), demos, base))
    return float(np.median(ours)), float(np.median(theirs)), sum(len(x) for x, _ in demos)


def bench_fit(n_demos: int, l_a: int, n_goal_states, repeats: int) -> float:
    demos = make_demos(n_demos, l_a, 8, seed=1)
    times = []
    for r in range(repeats):
        t0 = time.perf_counter()
        KeyframeDBN(n_goal_states=n_goal_states, random_state=r).fit(demos)
        times.append(time.perf_counter() - t0)
    return float(np.median(times))


def bench_encoder(n_points: int, repeats: int = 200) -> float:
    rng = np.random.default_rng(0)
    cloud = (rng.random((n_points, 3)) * [0.4, 0.3, 0.3]).astype(np.float32)
    enc = GridDescriptor()
    enc.encode(cloud)
    t0 = time.perf_counter()
    for _ in range(repeats):
        enc.encode(cloud)
    return (time.perf_counter() - t0) / repeats


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=5)
    args = ap.parse_args(argv)
    logging.getLogger("hmmlearn").setLevel(logging.ERROR)  # its degenerate-model notices
    # one BLAS thread for both: threads only slow tiny matrices down (fair to hmmlearn)
    with threadpool_limits(limits=1):
        _tables(args.repeats)
    return 0


def _tables(repeats: int) -> None:
    print("## EM time per iteration (median of", repeats, "runs,", N_ITER, "iterations)\n")
    print("| data | l_A x l_G | keyframes | kflog (ms/iter) | hmmlearn (ms/iter) | ratio |")
    print("|---|---|---|---|---|---|")
    for label, n_demos in [("paper size: 6 demos", 6), ("10x: 60 demos", 60)]:
        ours, theirs, n_obs = bench_em(n_demos, 6, 4, repeats)
        print(f"| {label} | 6 x 4 | {n_obs} | {ours * 1e3:.2f} | {theirs * 1e3:.2f} "
              f"| {ours / theirs:.2f} |")
    print("\n## Full fit (GMM init with n_init=10 + EM to tol)\n")
    print("| data | n_goal_states | fit time (s) |")
    print("|---|---|---|")
    for n_goal_states in (4, "auto"):
        t = bench_fit(6, 6, n_goal_states, repeats)
        print(f"| 6 demos x 6 keyframes | {n_goal_states} | {t:.3f} |")
    print("\n## Point-cloud encoder (grid-occupancy-v1, default 16x8x8 grid)\n")
    print("| points | ms per cloud |")
    print("|---|---|")
    for n in (2000, 5000, 20000):
        print(f"| {n} | {bench_encoder(n) * 1e3:.2f} |")


if __name__ == "__main__":
    sys.exit(main())
