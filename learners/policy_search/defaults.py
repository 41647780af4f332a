"""The policy search's default numbers, in one numpy-free module.

Every module of :mod:`learners.policy_search` takes its defaults from here, and so can a
command line that only prints them (``kflog --help`` imports nothing heavier).
"""

#: Eagerness of the reward-weighted average (docs/algorithms.md §7; PI2 literature default).
H = 10.0
#: Covariance floor (variance, in pose coordinates): (5 mm)^2. About the expert noise
#: of the demonstrations; below it rollouts differ less than the execution noise.
COVARIANCE_FLOOR = 0.005**2
#: Default initial exploration std of the position (m): see docs/repair.md. The DBN's
#: action covariance (~5 mm expert noise) cannot reach 5-14 cm perturbations; 4 cm
#: beat 3 cm on close-box-2 and open-box-2 on held-out seeds (5 cm cost precision).
POSITION_STD = 0.04
#: Default initial exploration std of each quaternion component (~2.3 degrees).
QUATERNION_STD = 0.02
#: Default number of UCB candidates per rollout: cheap to score, dense enough that
#: the best of them is near the best of the Gaussian's 2-sigma ball in 3-D.
N_CANDIDATES = 64
#: Default UCB exploration weight: mu + 1 sigma. The candidates already come from the
#: search distribution, which does the exploring; with 2 sigma close-box-2 repairs crept
#: up a few return points per episode (measured in docs/repair.md, hyper-parameters).
ALPHA = 1.0
#: K, rollouts per episode, and the episode budget per sub-goal (docs/algorithms.md §9.1).
ROLLOUTS_PER_EPISODE = 6
MAX_EPISODES = 8
#: The rule presets' names (:data:`learners.policy_search.RULES`), the default first.
RULE_NAMES: tuple[str, ...] = ("kflog", "paper", "lean")
DEFAULT_RULES = RULE_NAMES[0]
