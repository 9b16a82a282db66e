"""How closely a fast path must agree with the plain computation it replaces (not a test file).

Equal up to floating-point rounding, not bit for bit: reordering a sum or fusing two steps is an
honest refactor and must not break a test, while a wrong term (a skipped building, a missed column)
is off by far more than this."""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike

RTOL = 1e-9
ATOL_M = 1e-9  # metres (and the dimensionless cost terms)
ATOL_FLOAT32_M = 1e-5  # tables stored as float32: ~7 significant digits of values up to ~1 km


def assert_close(got: ArrayLike, want: ArrayLike, *, atol: float = ATOL_M) -> None:
    np.testing.assert_allclose(got, want, rtol=RTOL, atol=atol)
