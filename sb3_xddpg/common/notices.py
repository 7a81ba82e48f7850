"""
The package's warnings, attributed to the user's line: :func:`warn` names the first caller outside sb3-xddpg and
Stable-Baselines3, so that a warning raised deep in ``learn`` or ``save`` points at the script's ``model.learn(...)``
and Python's warning filters (``-W``, ``filterwarnings`` by module) see the user's module.
"""

import os
import sys
import warnings

import stable_baselines3

_LIBRARIES = tuple(os.path.dirname(path) + os.sep for path in (os.path.dirname(__file__), stable_baselines3.__file__))


def warn(message: str, category: type[Warning] = UserWarning) -> None:
    """
    Issue ``warnings.warn(message, category)`` at the first frame outside sb3-xddpg and Stable-Baselines3. When the
    program is the package's own (``python -m sb3_xddpg.quickstart``, ``python -m sb3_xddpg.study``: the frame
    outside is ``runpy``'s), at the package's outermost frame instead.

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
