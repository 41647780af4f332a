"""Inspection in Rerun and re-execution in the simulation (see docs/views.md).

* :mod:`replay.view` -- ``log_files(rec, paths)``: logs to a ``rr.RecordingStream`` and
  sends the blueprint; ``new_stream()`` makes a stream without global state.
* :mod:`replay.log_to_rerun` -- ``log_session(rec, triples, run=...)`` for any iterable of
  ``(topic, log_time_ns, message)``; ``SessionMapper``, the mapping one message at a time.
* :mod:`replay.live` -- ``open_target(target)``, ``LiveSink(rec)``: ``--live``, the mapping
  applied to each message as a LogWriter writes it.
* :mod:`replay.blueprint` -- ``build_blueprint(summaries)``, a pure function.
* :mod:`replay.rrd_read` -- ``read_rrd(path)``: a saved ``.rrd`` back as rows.
* :mod:`replay.reexecute` -- ``demonstration_segment``, ``reexecute(segment) ->
  ReplayReport``: a demonstration's keyframes again in the simulation.
* :mod:`replay.repair_replay` -- ``replay_repair(reader) -> list[ExecutionCheck]``: every
  execution of a repair log, exactly as the repair ran it.

Nothing here is imported by ``kflog`` or ``learners`` at import time; rerun is imported
only by these modules.
"""
