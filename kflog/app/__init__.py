"""kflog's application layer: the ``kflog`` command, the pipeline, experiments, the demo.

It sits above both kflog's core (log, sim, robot, skill, execution, record, learn,
improve, reupdate) and :mod:`replay` (Rerun views); neither of those imports it.
"""
