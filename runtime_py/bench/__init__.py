"""The benchmarks of ``python -m runtime_py bench``, ``bench-c``, ``bench-loop`` and
``python -m runtime_py.bench.edit``."""
