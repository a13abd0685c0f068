"""Sweeps as a library: a spec expanded to cells (one pipeline command each), a sweep folder,
its cells run as Ray tasks, their state, and the sweep's tables (``transfer.sweep`` is the
command line over it; see its docstring for the spec's format): ``spec`` (spec, cells, sweep
folder), ``execution`` (Ray), ``status`` and ``report``.

Every cell is a run folder ``DIR/cells/NAME`` made by the pipelines' own command (recorded in
``DIR/sweep.json``), so the cells share the ground-truth baselines in ``DIR/cells/baselines``.
A finished cell keeps what its tables and agreement need (configuration, results, report, final
policies, the rewards it used) and drops its checkpoints and recordings. Cells run as Ray tasks
of one CPU each, on a local instance or a cluster; a cell's process dies with the Ray worker
that runs it, so a kill -9 of the driver or of a worker loses at most the work since that cell's
last checkpoint.
"""
