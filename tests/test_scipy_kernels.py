import subprocess
import sys

import numpy as np
import pytest

from jarfix.numerics import scipy_kernels


def test_the_default_path_imports_neither_scipy_linalg_nor_scipy_special():
    code = (
        "import sys\n"
        "from jarfix.numerics import scipy_kernels\n"
        "try:\n"
        "    scipy_kernels._extension('scipy.linalg', '_flapack').dpbsv\n"
        "    scipy_kernels._extension('scipy.special', '_special_ufuncs').erf\n"
        "except (ImportError, AttributeError, OSError):\n"
        "    print('fallback')\n"
        "    sys.exit()\n"
        "from jarfix.cli import main\n"
        "import jarfix.pipeline, jarfix.decide.fix, jarfix.adapters.coco, jarfix.adapters.posetrack\n"
        "scipy_kernels.banded_cholesky_solve(), scipy_kernels.erf()\n"
        "print(sorted(m for m in ('scipy.linalg', 'scipy.special') if m in sys.modules))\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout.strip()
    if out == "fallback":
        pytest.skip("this scipy keeps dpbsv or erf in other modules: jarfix uses the public imports")
    assert out == "[]"


def test_the_kernels_are_scipys_own():
    from scipy.linalg import get_lapack_funcs
    from scipy.special import erf

    assert scipy_kernels.banded_cholesky_solve() is get_lapack_funcs("pbsv", (np.zeros(1),))
    assert scipy_kernels.erf() is erf


def test_a_scipy_of_another_layout_falls_back_to_the_public_import(monkeypatch):
    from scipy.linalg import get_lapack_funcs
    from scipy.special import erf

    def missing(package, name):
        raise ImportError(f"no {package}.{name}")

    monkeypatch.setattr(scipy_kernels, "_extension", missing)
    for kernel in (scipy_kernels.banded_cholesky_solve, scipy_kernels.erf):
        kernel.cache_clear()
    try:
        assert scipy_kernels.banded_cholesky_solve() is get_lapack_funcs("pbsv", (np.zeros(1),))
        assert scipy_kernels.erf() is erf
    finally:
        for kernel in (scipy_kernels.banded_cholesky_solve, scipy_kernels.erf):
            kernel.cache_clear()


def test_a_missing_extension_is_an_import_error():
    with pytest.raises(ImportError):
        scipy_kernels._extension("scipy.linalg", "_no_such_module")


def test_the_solver_solves_a_banded_system():
    rng = np.random.default_rng(0)
    a = rng.normal(size=(30, 30))
    band_matrix = np.triu(np.tril(a @ a.T + 30 * np.eye(30), 2), -2)
    band = np.zeros((3, 30))
    for k in range(3):  # lower storage: band[k, j] = A[j + k, j]
        band[k, : 30 - k] = np.diagonal(band_matrix, -k)
    b = rng.normal(size=30)
    _, x, info = scipy_kernels.banded_cholesky_solve()(band, b, lower=1)
    assert info == 0
    np.testing.assert_allclose(band_matrix @ x, b, atol=1e-10)
