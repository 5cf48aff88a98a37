"""What a run reports: its metrics (:mod:`.metrics`), its time-series file
(:mod:`.timeseries`) and plots (:mod:`.plots`); and ``python -m
runtime_py.report.results``, which writes docs/results/*.md, each page stamped
with its date, commit, machine and commands."""
