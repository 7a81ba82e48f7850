import os
import warnings

import pytest

import sb3_xddpg
from sb3_xddpg.common.notices import warn

# A function as if it were the package's (its code's file is in the package's folder), and a caller as runpy's.
PACKAGE_FILE = os.path.join(os.path.dirname(sb3_xddpg.__file__), "an_entry_point.py")


def package_function():
    namespace = {"warn": warn, "__name__": "sb3_xddpg.an_entry_point"}
    exec(compile("def raise_warning():\n    warn('found deep in the package')\n", PACKAGE_FILE, "exec"), namespace)
    return namespace["raise_warning"]


def test_a_warning_from_inside_the_package_names_its_callers_line():
    with pytest.warns(UserWarning, match="found deep in the package") as record:
        package_function()()
    (warning,) = record
    assert warning.filename == __file__


def test_a_warning_of_the_packages_own_program_names_the_package_not_runpy():
    namespace = {"__name__": "runpy"}
    exec(compile("def run_module(function):\n    function()\n", "<frozen runpy>", "exec"), namespace)
    with warnings.catch_warnings(record=True) as record:
        warnings.simplefilter("always")
        namespace["run_module"](package_function())  # python -m sb3_xddpg.<module>: runpy calls the package
    (warning,) = record
    assert (warning.filename, warning.lineno) == (PACKAGE_FILE, 2)
