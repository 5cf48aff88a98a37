"""modelgen: symbolic Stewart platform model and C code generator."""
from .version import __version__
from .params import ParameterError, ParameterWarning, Params, load_params, loads_params
from .model import Model, build_model

__all__ = ["ParameterError", "ParameterWarning", "Params", "load_params", "loads_params",
           "Model", "build_model", "__version__"]
