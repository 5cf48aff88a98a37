"""runtime_py: closed-loop simulation (EKF + feedback-linearizing LQR) on the
compiled generated functions of ``generated/``.

The simulation itself is the next stage of the project; for now the package
exposes the compiled model loader shared by the tests and scripts.
"""
from modelgen.compiled import CompiledModel, build_library

__all__ = ["CompiledModel", "build_library"]
