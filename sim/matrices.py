"""The constant matrices of the paper's notation: A, D, e, E, H, V, K."""
from __future__ import annotations

from functools import lru_cache

import numpy as np


@lru_cache(maxsize=64)
def _chain(N):
    A = np.eye(N - 1, N) + np.eye(N - 1, N, 1)
    D = np.eye(N - 1, N) - np.eye(N - 1, N, 1)
    e = np.ones(N)
    E = np.zeros((2 * N, 2))
    E[:N, 0] = 1.0
    E[N:, 1] = 1.0
    H = np.triu(np.ones((N, N - 1)))
    H[N - 1, :] = 0.0
    G = np.linalg.inv(D @ D.T)
    V = A.T @ G @ A
    K = A.T @ G @ D
    for M in (A, D, e, E, H, V, K):
        M.setflags(write=False)
    return A, D, e, E, H, V, K


def chain_matrices(N: int):
    """A, D, e, E, H, V = A^T (D D^T)^-1 A and K = A^T (D D^T)^-1 D for N links (read-only)."""
    return _chain(int(N))
