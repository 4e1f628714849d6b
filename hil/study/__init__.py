"""`tailbot study`: the dissertation's experiments as declarative matrices of seeded HIL trials.

spec.py (study files), trial.py (one trial = one `tailbot sim` run), engine.py (resumable, parallel
on the calibration campaigns' run engine: processes or dask), summary.py (per-cell statistics and
the Markdown table), plots.py (the dissertation's figure forms), cli.py (the command).
"""
