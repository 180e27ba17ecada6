"""The path interface shared by the Python shell and the compiled kernels."""
from __future__ import annotations

import numpy as np

KIND_CIRCLE = 0
KIND_LINE = 1
KIND_ELLIPSE = 2
KIND_SPLINE = 3


class Path:
    """An implicit curve h(p) = 0 with dh != 0 on it (section IV).

    Subclasses are frozen dataclasses. ``kind`` and ``data()`` are what the compiled
    kernel :func:`snakevhc.control.paths.kernel.path_eval` reads; ``eval`` is the
    readable reference of the same h, gradient and Hessian.
    """

    kind: int = -1
    h_units: str = "m"

    def data(self) -> np.ndarray:
        """Float64 array the kernel reads for this path."""
        raise NotImplementedError

    def eval(self, p) -> tuple[float, np.ndarray, np.ndarray]:
        """h(p), its gradient (2,) and Hessian (2, 2)."""
        raise NotImplementedError

    def distance(self, P: np.ndarray) -> np.ndarray:
        """Unsigned Euclidean distance in metres from each row of P (n, 2) to the curve."""
        raise NotImplementedError

    def sample(self, n: int = 400) -> np.ndarray:
        """Points (n, 2) along the curve, in the direction of travel, for drawing."""
        raise NotImplementedError

    def end_passed(self, hint: np.ndarray) -> bool:
        """True when an open path's end was passed (from the kernel's hint state)."""
        return False

    def to_dict(self) -> dict:
        """Scenario-file form of this path."""
        raise NotImplementedError
