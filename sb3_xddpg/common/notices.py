"""The package's warnings, attributed to the user's line (the first caller outside sb3-xddpg and SB3)."""

import os
import sys
import warnings

import stable_baselines3

_LIBRARIES = tuple(os.path.dirname(path) + os.sep for path in (os.path.dirname(__file__), stable_baselines3.__file__))


def warn(message: str, category: type[Warning] = UserWarning) -> None:
    """
    ``warnings.warn`` at the first frame outside sb3-xddpg and SB3 (under ``python -m``, the package's outermost).

    :param message: The warning's text
    :param category: The warning's class
    """
    frame = sys._getframe(1)
    stacklevel = 2  # this function's caller
    while frame.f_back is not None and frame.f_code.co_filename.startswith(_LIBRARIES):
        if frame.f_back.f_globals.get("__name__") == "runpy":
            break
        frame = frame.f_back
        stacklevel += 1
    warnings.warn(message, category, stacklevel=stacklevel)
