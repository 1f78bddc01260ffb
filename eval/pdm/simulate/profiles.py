"""Reference profiles of NavSim's ``BatchLQRTracker``, fitted once from the proposals' poses.

NavSim's ``get_velocity_curvature_profiles_with_derivatives_from_poses``, for ``T`` poses at ``dt``:

1. Velocity: minimise ``sum_i |d_i - dt v_i (cos h_i, sin h_i)|^2 + jerk_penalty |R (v_0, a)|^2`` over the
   velocities ``v_0 .. v_{T-2}`` of the ``T - 1`` displacements ``d_i`` (``a_j = (v_{j+1} - v_j) / dt``, ``h_i`` the
   heading at the start of each displacement, ``R`` NavSim's regulariser, see ``jerk_penalty_rows``). NavSim solves
   it in ``(v_0, a)`` with a pseudo-inverse per proposal; written in ``v`` the normal matrix is the same for every
   proposal (``cos^2 + sin^2 = 1``), so one small solve serves the batch.
2. Curvature: minimise ``sum_i (dh_i - dt v_i k_i)^2 + curvature_rate_penalty sum_j r_j^2 + initial_penalty k_0^2``
   with ``r_j = (k_{j+1} - k_j) / dt`` and ``dh_i`` the wrapped heading displacements; in ``k`` this is a tridiagonal
   system per proposal (Thomas algorithm, vectorised over proposals).

Same minimisers as NavSim's (unique: both normal matrices are positive definite); rounding differs at ~1e-13.
"""

from __future__ import annotations

import numpy as np

from eval.pdm.frames import normalize_angle
from eval.pdm.inputs import FloatArray


def jerk_penalty_rows(num_velocities: int) -> FloatArray:
    """NavSim's regulariser on ``(v_0, a_0 .. a_{M-2})``, ``M = num_velocities``: [max(M - 2, 0), M] float64.

    Meant as the differences ``a_{j+1} - a_j``, but NavSim's (and nuPlan's) ``_make_banded_difference_matrix``
    writes the ``-1`` diagonal over the ``+1`` one, so row ``j < M - 3`` is ``-a_j`` and only the last row is
    ``a_{M-2} - a_{M-3}``: the fit penalises acceleration itself, not jerk. Reproduced as NavSim runs it.
    """
    num_rows = max(num_velocities - 2, 0)
    rows = np.zeros((num_rows, num_velocities), dtype=np.float64)
    if num_rows:
        index = np.arange(num_rows)
        rows[index, index + 1] = -1.0
        rows[-1, -1] = 1.0
    return rows


def fit_velocity_profile(poses: FloatArray, dt_s: float, jerk_penalty: float) -> FloatArray:
    """Velocity profile [m/s] fitted to ``poses: [P, T, 3]`` (x, y, heading) at ``dt_s``: [P, T - 1] float64."""
    num_velocities = poses.shape[1] - 1
    displacement = np.diff(poses[:, :, :2], axis=1)
    headings = poses[:, :-1, 2]
    projected = np.cos(headings) * displacement[..., 0] + np.sin(headings) * displacement[..., 1]

    # (v_0, a_0 .. a_{M-2}) = to_accelerations @ (v_0 .. v_{M-1})
    to_accelerations = np.zeros((num_velocities, num_velocities), dtype=np.float64)
    to_accelerations[0, 0] = 1.0
    index = np.arange(1, num_velocities)
    to_accelerations[index, index] = 1.0 / dt_s
    to_accelerations[index, index - 1] = -1.0 / dt_s
    penalty = jerk_penalty_rows(num_velocities) @ to_accelerations
    normal = dt_s**2 * np.eye(num_velocities) + jerk_penalty * (penalty.T @ penalty)
    return np.linalg.solve(normal, dt_s * projected.T).T


def fit_curvature_profile(
    poses: FloatArray,
    velocity_profile: FloatArray,
    dt_s: float,
    curvature_rate_penalty: float,
    initial_curvature_penalty: float,
) -> FloatArray:
    """Curvature profile [1/m] fitted to ``poses: [P, T, 3]`` and ``velocity_profile: [P, T - 1]``: [P, T - 1]."""
    heading_displacement = normalize_angle(np.diff(poses[:, :, 2], axis=1))
    weight = velocity_profile * dt_s
    coupling = curvature_rate_penalty / dt_s**2

    num = velocity_profile.shape[1]
    laplacian_diagonal = np.full(num, 2.0 * coupling)
    laplacian_diagonal[[0, -1]] = coupling
    if num == 1:
        laplacian_diagonal[0] = 0.0
    diagonal = weight**2 + laplacian_diagonal
    diagonal[:, 0] += initial_curvature_penalty
    rhs = weight * heading_displacement
    return solve_symmetric_tridiagonal(diagonal.T, -coupling, rhs.T).T


def solve_symmetric_tridiagonal(diagonal: FloatArray, off_diagonal: float, rhs: FloatArray) -> FloatArray:
    """Thomas algorithm, batched over columns: ``diagonal, rhs: [n, P]``, constant off-diagonal -> [n, P]."""
    num = diagonal.shape[0]
    upper = np.empty_like(diagonal)
    forward = np.empty_like(rhs)
    upper[0] = off_diagonal / diagonal[0]
    forward[0] = rhs[0] / diagonal[0]
    for i in range(1, num):
        pivot = diagonal[i] - off_diagonal * upper[i - 1]
        upper[i] = off_diagonal / pivot
        forward[i] = (rhs[i] - off_diagonal * forward[i - 1]) / pivot
    solution = np.empty_like(rhs)
    solution[-1] = forward[-1]
    for i in range(num - 2, -1, -1):
        solution[i] = forward[i] - upper[i] * solution[i + 1]
    return solution


def reference_schedule(
    velocity_profile: FloatArray, curvature_profile: FloatArray, horizon_steps: int
) -> tuple[FloatArray, FloatArray]:
    """Per step ``t`` of ``[P, M]`` profiles: the reference velocity at ``min(t + H, M - 1)`` -> [M, P] and the
    curvature look-ahead ``k[min(t + k, M - 1)]`` for k < H -> [M, P, H] (NavSim pads with the last reference)."""
    num = velocity_profile.shape[1]
    steps = np.arange(num)
    reference_index = np.minimum(steps + horizon_steps, num - 1)
    window_index = np.minimum(steps[:, None] + np.arange(horizon_steps)[None, :], num - 1)
    return velocity_profile[:, reference_index].T, np.moveaxis(curvature_profile[:, window_index], 0, 1)
