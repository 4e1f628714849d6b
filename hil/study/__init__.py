"""`tailbot study`: the dissertation's experiments as declarative matrices of seeded trials.

spec.py (study files and their kinds), trial.py (one trial: a `tailbot sim` run, a calibration run of
a primitive, or a multi-object planning run), engine.py (resumable, parallel on the calibration
campaigns' run engine: processes or dask), summary.py / summary_primitive.py / summary_plan.py
(per-cell statistics and the Markdown tables), plots.py (the dissertation's figure forms), cli.py
(the command).
"""
