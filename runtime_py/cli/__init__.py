"""The command line, ``python -m runtime_py`` (``runtime-py``): the parser and one
module per command group."""
