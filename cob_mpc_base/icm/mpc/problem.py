"""
The MPC's prediction model over the horizon, condensed.

State x = (phi, theta, phi_dot, theta_dot), input u = (phi_ddot, theta_ddot), period dt:
x_{k+1} = A x_k + B u_k, A = [[I, dt I], [0, I]], B = [[dt^2/2 I], [dt I]], horizon N.

The dynamics are linear, so the predicted positions and rates of k = 1..N are an affine
function of the whole input sequence U = (u_phi,0..N-1, u_theta,0..N-1) (2N):

    z = (P_phi, P_theta, V_phi, V_theta) (4N) = z_free(x0) + M U,   z_free = Kx x0,

with p_k = p_0 + k dt v_0 + sum_{j<k} (k - j - 1/2) dt^2 u_j (the rows of ``Tp``) and
v_k = v_0 + sum_{j<k} dt u_j (``Tv``). Everything here is built once per horizon.
"""

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class Horizon:
    """The condensed prediction z = Kx x0 + M U over N steps of dt, and its blocks."""

    n: int                  # N, steps
    dt: float               # s, period
    kdt: np.ndarray         # (N,) k dt, k = 1..N
    Tp: np.ndarray          # (N, N) p_k of u_j, one axis
    Tv: np.ndarray          # (N, N) v_k of u_j, one axis
    M: np.ndarray           # (4N, 2N) z of U
    MT: np.ndarray          # (2N, 4N) M', contiguous
    Mv: np.ndarray          # (2N, 2N) the rates (axis, k) of U
    MpT: np.ndarray         # (2N, 2N) the positions' block of M, transposed
    Kx: np.ndarray          # (4N, 4) z_free of x0
    tp_reach: float         # max_k |Tp[k]|: how far one unit of |u| moves a position

    def predict(self, x: np.ndarray, U: np.ndarray) -> np.ndarray:
        """Return the predicted states (N+1, 4) of U from x; row 0 is x."""
        return self.states(x, self.Kx @ x + self.M @ U)

    def states(self, x: np.ndarray, Z: np.ndarray) -> np.ndarray:
        """Return the horizon of states of a prediction z (4N) from x: (N+1, 4), row 0 x."""
        hor = np.empty((self.n + 1, 4))
        hor[0] = x
        hor[1:] = Z.reshape(4, self.n).T
        return hor

    def shifted(self, U: np.ndarray) -> np.ndarray:
        """Return U (2N,) shifted by one step per axis, the last input repeated."""
        n = self.n
        out = np.empty(2 * n)
        out[:n - 1], out[n - 1] = U[1:n], U[n - 1]
        out[n:2 * n - 1], out[2 * n - 1] = U[n + 1:], U[2 * n - 1]
        return out


def horizon(n: int, dt: float) -> Horizon:
    """Return the ``Horizon`` of N = n steps of period dt."""
    k = np.arange(1, n + 1)[:, None]
    j = np.arange(n)[None, :]
    # rows k = 1..N, columns j = 0..N-1: p_k and v_k as functions of u_j
    Tp = np.where(j < k, (k - j - 0.5) * dt * dt, 0.0)
    Tv = np.where(j < k, dt, 0.0)
    z = np.zeros((n, n))
    M = np.block([[Tp, z], [z, Tp], [Tv, z], [z, Tv]])
    kdt = k[:, 0] * dt
    one, zero = np.ones(n), np.zeros(n)
    Kx = np.vstack([np.column_stack([one, zero, kdt, zero]),
                    np.column_stack([zero, one, zero, kdt]),
                    np.column_stack([zero, zero, one, zero]),
                    np.column_stack([zero, zero, zero, one])])
    return Horizon(n=n, dt=dt, kdt=kdt, Tp=Tp, Tv=Tv, M=M, MT=M.T.copy(),
                   Mv=np.block([[Tv, z], [z, Tv]]),
                   MpT=np.block([[Tp, z], [z, Tp]]).T,
                   Kx=Kx, tp_reach=float(np.linalg.norm(Tp, axis=1).max()))
