"""Reports made from the commands' own outputs: ``python -m runtime_py.report.results``
writes docs/results/*.md, each page stamped with its date, commit, machine and commands."""
