"""Tracking-error dynamics and the Lyapunov matrix of the adaptive law (eq. 3.8-3.10, 3.12).

    de/dt = A e + b_e (F - F_hat),   e = [ integral(xd - x), xd - x, xd' - v ]
    A = [[0, 1, 0], [0, 0, 1], [-ki, -kp, -kd]],   b_e = [0, 0, 1]^T
    A^T P + P A = -Q,   P = P^T > 0

(the sign of the forcing follows from m = 1, u = uL + F_hat: e3' = xd'' - (u - F)).
The adaptive law uses the row b_e^T P, i.e. the last row of P.

For a mass m (u = m xd'' + ..., `ControllerParams.mass`) the same error vector obeys
m e3' = -ki e1 - kp e2 - kd e3 + (F - F_hat): A is the companion matrix of the gains over
m and the forcing is b_e / m, so the row is (b_e / m)^T P with that A (`design(...,
mass=m)`). Gains scaled by m (kp = 3 m, ...) give the thesis' A and P, and the row over m.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass
from fractions import Fraction

import numpy as np

B_E = np.array([0.0, 0.0, 1.0])


def error_matrix(kp: float, kd: float, ki: float) -> np.ndarray:
    """A of eq. 3.9 (companion form of s^3 + kd s^2 + kp s + ki)."""
    return np.array([[0.0, 1.0, 0.0], [0.0, 0.0, 1.0], [-ki, -kp, -kd]])


def is_hurwitz(a: np.ndarray) -> bool:
    """All eigenvalues in the open left half plane."""
    return bool(np.max(np.linalg.eigvals(a).real) < 0.0)


def solve_lyapunov(a: np.ndarray, q: np.ndarray) -> np.ndarray:
    """The symmetric X with A^T X + X A = -Q, solved exactly in rational arithmetic.

    The n (n + 1) / 2 unknowns x_ij (i <= j) satisfy (A^T X + X A)_ij = -q_ij; the floats
    of A and Q are taken as exact fractions, the linear system is solved by Gauss-Jordan
    elimination on `fractions.Fraction`, and each x_ij is rounded once to a double. So X
    is the correctly rounded solution, the same on every machine and library build (a
    LAPACK solve differs in the last bits between builds, and the adaptive law's s and the
    fixed-point pb words are made of it). Unique when no two eigenvalues of A sum to zero,
    which holds for a Hurwitz A.
    """
    n = a.shape[0]
    fa = [[Fraction(float(a[i, j])) for j in range(n)] for i in range(n)]
    pairs = [(i, j) for i in range(n) for j in range(i, n)]
    col = {pair: k for k, pair in enumerate(pairs)}

    def unknown(i: int, j: int) -> int:
        return col[(i, j) if i <= j else (j, i)]

    rows: list[list[Fraction]] = []
    for i, j in pairs:  # (A^T X)_ij + (X A)_ij = sum_k a_ki x_kj + x_ik a_kj
        row = [Fraction(0)] * (len(pairs) + 1)
        for k in range(n):
            row[unknown(k, j)] += fa[k][i]
            row[unknown(i, k)] += fa[k][j]
        row[-1] = -Fraction(float(q[i, j]))
        rows.append(row)
    m = len(pairs)
    for c in range(m):
        pivot = next((r for r in range(c, m) if rows[r][c] != 0), None)
        if pivot is None:
            raise ValueError("A^T X + X A = -Q has no unique solution (A not Hurwitz)")
        rows[c], rows[pivot] = rows[pivot], rows[c]
        inv = 1 / rows[c][c]
        rows[c] = [v * inv for v in rows[c]]
        for r in range(m):
            if r != c and rows[r][c] != 0:
                f = rows[r][c]
                rows[r] = [v - f * w for v, w in zip(rows[r], rows[c], strict=True)]
    x = np.empty((n, n))
    for (i, j), k in col.items():
        x[i, j] = x[j, i] = float(rows[k][-1])
    return x


def lyapunov_p(a: np.ndarray, q: np.ndarray) -> np.ndarray:
    """P solving A^T P + P A = -Q; raises if A is not Hurwitz or P is not SPD."""
    if not is_hurwitz(a):
        raise ValueError(f"A is not Hurwitz (eigenvalues {np.linalg.eigvals(a)}); "
                         "the PID gains must satisfy kd kp > ki > 0")
    q = np.asarray(q, dtype=float)
    if not np.allclose(q, q.T) or np.min(np.linalg.eigvalsh(q)) <= 0.0:
        raise ValueError("Q must be symmetric positive definite")
    p = solve_lyapunov(a, q)
    if np.min(np.linalg.eigvalsh(p)) <= 0.0:
        raise ValueError(f"P is not positive definite: eigenvalues {np.linalg.eigvalsh(p)}")
    return p


@dataclass(frozen=True)
class LyapunovDesign:
    """A, Q, P and the row b_e^T P the adaptive law multiplies the error vector by."""

    a: np.ndarray
    q: np.ndarray
    p: np.ndarray
    mass: float = 1.0  # the forcing is b_e / mass

    @property
    def b(self) -> np.ndarray:
        """The forcing vector b_e / m."""
        return B_E / self.mass

    @property
    def pb_row(self) -> tuple[float, float, float]:
        """(b_e / m)^T P (3 floats): s = pb_row . e in eq. 3.10."""
        r = self.b @ self.p
        return (float(r[0]), float(r[1]), float(r[2]))

    @property
    def lambda_p(self) -> tuple[float, float]:
        """(lambda_min(P), lambda_max(P))."""
        ev = np.linalg.eigvalsh(self.p)
        return float(ev[0]), float(ev[-1])

    @property
    def lambda_q_min(self) -> float:
        return float(np.min(np.linalg.eigvalsh(self.q)))

    def residual(self) -> float:
        """max |A^T P + P A + Q|, ~1e-15 for a correct solve."""
        return float(np.max(np.abs(self.a.T @ self.p + self.p @ self.a + self.q)))


def design(kp: float, kd: float, ki: float,
           q_diag: tuple[float, float, float] = (1.0, 1.0, 1.0), mass: float = 1.0
           ) -> LyapunovDesign:
    """Lyapunov design for PID gains (kp, kd, ki), Q = diag(q_diag) and mass m: A of the
    gains over m (the same floats for m = 1)."""
    if not mass > 0.0:
        raise ValueError(f"mass must be > 0, got {mass!r}")
    a = error_matrix(kp / mass, kd / mass, ki / mass)
    q = np.diag(np.asarray(q_diag, dtype=float))
    return LyapunovDesign(a, q, lyapunov_p(a, q), mass)


@functools.lru_cache(maxsize=4096)
def pb_row(kp: float, kd: float, ki: float,
           q_diag: tuple[float, float, float] = (1.0, 1.0, 1.0), mass: float = 1.0
           ) -> tuple[float, float, float]:
    """(b_e / m)^T P for the adaptive law (eq. 3.10); cached (the exact solve takes ~1 ms,
    and a study builds thousands of compensators with the same gains)."""
    return design(kp, kd, ki, q_diag, mass).pb_row
