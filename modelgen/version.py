"""The generator's version: in every generated file's header and manifest,
and in the runtime's outputs (``modelgen.__version__``)."""
__version__ = "0.1.0"
