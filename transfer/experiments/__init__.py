"""The transfer experiments: their configuration, run folders, stages and reports.

``config`` (budgets, the resolved configuration and its overrides), ``folders`` (run folders:
stage bookkeeping, metrics, demonstrations), ``stages`` (the resumable stages: ML-IRL, SAC in
the destination, the shared ground truth), ``report`` (results.json, report.md, curves) and
``cli`` (the arguments the two commands share). ``python -m transfer.reward`` and
``python -m transfer.data`` put them together.
"""
