"""The comparison protocol's fixed numbers (docs/algorithms.md §10.8), numpy-free.

:mod:`kflog.app.experiment.stats` computes with them; ``kflog compare --help`` prints
them without importing numpy or scipy.
"""

#: The difference the power rule sizes a sweep for: 20% of the reference method's mean
#: primary metric, with 80% power at a two-sided alpha of 0.05.
EFFECT = 0.2
ALPHA = 0.05
POWER = 0.8
