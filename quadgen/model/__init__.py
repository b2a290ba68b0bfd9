"""The single symbolic source: vehicle dynamics, controller, gain law and reward in CasADi."""

from quadgen.model.functions import FUNCTION_NAMES, build
from quadgen.model.params import Params, ParamsError, load_params

__all__ = ["FUNCTION_NAMES", "Params", "ParamsError", "build", "load_params"]
