"""modelgen: symbolic Stewart platform model and C code generator."""
from .version import __version__
from .params import ParameterError, ParameterWarning, Params, load_params, loads_params


def __getattr__(name: str):
    """``Model`` and ``build_model`` load CasADi's model on first use (PEP 562):
    commands that never build it start without it."""
    if name in ("Model", "build_model"):
        from . import model
        return getattr(model, name)
    raise AttributeError(f"module 'modelgen' has no attribute {name!r}")


__all__ = ["ParameterError", "ParameterWarning", "Params", "load_params", "loads_params",
           "Model", "build_model", "__version__"]
