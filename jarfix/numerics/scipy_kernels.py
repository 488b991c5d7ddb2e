"""The two compiled scipy functions of the default path, without importing their subpackages.

Importing scipy.linalg or scipy.special costs 0.3-0.4 CPU-seconds, mostly in scipy's array-API
layer, which imports most of numpy's submodules (numpy.f2py, numpy.testing, ...): 5 % of the CPU
time of correcting the Penn Action folder, and all of it before the workers start, so 8 % of its
wall time (docs/speed.md). The default path needs one LAPACK routine (dpbsv, the
banded Cholesky solve of the limb lengths and of the detector profile's smoother) and one ufunc
(erf, the refiner's GELU). Each is taken from the scipy extension module that defines it, loaded
on its own: the very object that scipy.linalg and scipy.special hand out (tests/test_scipy_kernels.py
checks), so results are the same to the bit. Where scipy's layout differs from the one expected,
the public import is used instead.
"""

from __future__ import annotations

import importlib.machinery
import importlib.util
import os
import sys
from functools import cache

import numpy as np


def _extension(package: str, name: str):
    """scipy's compiled module ``package.name`` (e.g. scipy.linalg._flapack), loaded without running
    ``package``'s __init__; registered under its own name, so that a later import of ``package``
    finds and uses it."""
    full = f"{package}.{name}"
    if full in sys.modules:
        return sys.modules[full]
    import scipy  # the top-level package only: light

    folder = os.path.join(os.path.dirname(scipy.__file__), *package.split(".")[1:])
    found = importlib.machinery.PathFinder.find_spec(name, [folder])
    if found is None or not isinstance(found.loader, importlib.machinery.ExtensionFileLoader):
        raise ImportError(f"no compiled {full} in {folder}")
    spec = importlib.util.spec_from_file_location(full, found.origin)
    module = importlib.util.module_from_spec(spec)
    sys.modules[full] = module
    try:
        spec.loader.exec_module(module)
    except BaseException:
        del sys.modules[full]
        raise
    return module


@cache
def banded_cholesky_solve():
    """LAPACK's dpbsv as scipy.linalg.get_lapack_funcs("pbsv") gives it for float64 arrays."""
    try:
        return _extension("scipy.linalg", "_flapack").dpbsv
    except (ImportError, AttributeError, OSError):
        from scipy.linalg import get_lapack_funcs

        return get_lapack_funcs("pbsv", (np.zeros(1),))


@cache
def erf():
    """scipy.special.erf."""
    try:
        return _extension("scipy.special", "_special_ufuncs").erf
    except (ImportError, AttributeError, OSError):
        from scipy.special import erf as public

        return public
