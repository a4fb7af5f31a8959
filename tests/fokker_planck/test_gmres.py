"""Tests of the one restarted-GMRES driver of the Fokker-Planck solver
(stickslip.fokker_planck.krylov.gmres_cycle / gmres_rate_scaled)."""

from __future__ import annotations

import numpy as np
import pytest
import scipy.sparse as sp

from stickslip.errors import ResolutionError
from stickslip.fokker_planck.krylov import gmres_cycle, gmres_rate_scaled, rate_scaled_residual


def _birth_death(n: int, up: float, down: float) -> sp.csr_matrix:
    """``I - G`` for the generator of a birth-death chain (rates ``up``, ``down``): an
    M-matrix with unit column sums, the form of an implicit Euler step."""
    off_up = np.full(n - 1, up)
    off_dn = np.full(n - 1, down)
    out = np.zeros(n)
    out[:-1] += up
    out[1:] += down
    G = sp.diags([off_up, -out, off_dn], [-1, 0, 1], format="csr")
    return (sp.identity(n, format="csr") - G).tocsr()


def test_one_cycle_of_n_steps_solves_an_n_by_n_system_exactly():
    """GMRES terminates in n steps on an n x n system (the Krylov space is everything): with
    rtol 0 and restart n the one cycle gives the solution of A x = b to rounding."""
    n = 12
    A = _birth_death(n, 3.0, 0.5)
    x_true = np.linspace(1.0, 2.0, n)
    b = A @ x_true
    x, steps = gmres_cycle(A, b, np.zeros(n), lambda y: y, 0.0, n)
    assert steps == n
    # rounding of 12 Arnoldi steps on a matrix of norm ~8 and condition ~1e2
    assert np.abs(x - x_true).max() <= 1e-10


def test_an_exact_preconditioner_solves_in_one_step():
    """Right preconditioning by A^-1 itself makes A M^-1 = I: one step, exact."""
    n = 30
    A = _birth_death(n, 1.0, 2.0)
    Ad = A.toarray()
    x_true = np.cos(np.arange(n))
    b = A @ x_true
    x, steps, scaled = gmres_rate_scaled(
        A, b, None, lambda y: np.linalg.solve(Ad, y), 1e-12, rtol=1e-3, tighten=1e-2, max_cycles=4
    )
    assert steps == 1
    assert scaled <= 1e-12
    assert np.abs(x - x_true).max() <= 1e-12  # a dense solve of condition ~1e2


def test_restarted_cycles_stop_on_the_rate_scaled_residual():
    """Short cycles (restart 3) with a Jacobi preconditioner: the driver restarts until the
    rate-scaled residual it returns (and that of the returned x) is below accept, tightening
    its cycle aim, and its step count is what the cycles did."""
    n = 200
    A = _birth_death(n, 40.0, 25.0)  # rates 1e1 .. 1e2 against the unit diagonal
    x_true = 1.0 + np.sin(np.arange(n) / 7.0)
    b = A @ x_true
    dinv = 1.0 / A.diagonal()
    seen = []
    x, steps, scaled = gmres_rate_scaled(
        A,
        b,
        None,
        lambda y: dinv * y,
        1e-12,
        rtol=1e-3,
        tighten=1e-2,
        max_cycles=400,
        restart=3,
        on_cycle=seen.append,
    )
    assert scaled <= 1e-12
    assert scaled == rate_scaled_residual(A @ x - b, np.abs(A.diagonal()), x)
    assert len(seen) >= 1 and seen[-1] < steps <= 3 * (len(seen) + 1)
    # |x - x*| <= |A^-1| |r|: the residual bound times the condition (~1e3 here)
    assert np.abs(x - x_true).max() <= 1e-7


def test_a_warm_start_at_the_solution_takes_no_further_cycle():
    """Started at the exact solution (residual zero) the driver returns it after no step."""
    n = 20
    A = _birth_death(n, 2.0, 1.0)
    x_true = np.arange(1.0, n + 1.0)
    b = A @ x_true
    x, steps, scaled = gmres_rate_scaled(
        A, b, x_true, lambda y: y, 1e-12, rtol=1e-3, tighten=1e-2, max_cycles=4
    )
    assert steps == 0 and scaled == 0.0
    assert np.array_equal(x, x_true)


def test_not_converging_is_a_one_line_error_naming_the_system():
    """Too few cycles of too few steps: a ResolutionError naming the system, the scaled
    residual reached, the steps done and the remedy, in one line."""
    n = 200
    A = _birth_death(n, 40.0, 25.0)
    b = np.ones(n)
    with pytest.raises(
        ResolutionError,
        match=r"GMRES did not converge on the test system "
        r"\(scaled residual .* after 2 steps\); do X",
    ) as exc:
        gmres_rate_scaled(
            A,
            b,
            None,
            lambda y: y,
            1e-12,
            rtol=1e-3,
            tighten=1e-2,
            max_cycles=2,
            restart=1,
            what="the test system",
            advice="do X",
        )
    assert "\n" not in str(exc.value)


def test_flexible_cycles_pass_the_rounding_floor_of_a_single_precision_preconditioner():
    """A single-precision preconditioner (the inverse rounded to float32, applied in float32,
    as the Hermite form's incomplete LU is) floors a plain cycle's true rate-scaled residual
    near float32's rounding, so reaching 1e-12 takes restarts; flexible cycles (the
    preconditioned basis kept as applied) follow the recurrence below it, reach 1e-12 within
    their one cycle and stop there on the true residual, checked inside the cycle."""
    n = 200
    A = _birth_death(n, 40.0, 25.0)
    x_true = 1.0 + np.sin(np.arange(n) / 7.0)
    b = A @ x_true
    inv32 = np.linalg.inv(A.toarray()).astype(np.float32)

    def precond(y):
        return (inv32 @ y.astype(np.float32)).astype(float)

    x, steps = gmres_cycle(A, b, np.zeros(n), precond, 1e-14, n)
    plain = rate_scaled_residual(A @ x - b, np.abs(A.diagonal()), x)
    assert plain > 1e-10  # the rounding floor of the plain cycle
    cycles = []
    x, steps, scaled = gmres_rate_scaled(
        A,
        b,
        None,
        precond,
        1e-12,
        rtol=1e-14,
        tighten=1.0,
        max_cycles=4,
        restart=n,
        on_cycle=cycles.append,
        flexible=np.float32,
    )
    assert not cycles and scaled <= 1e-12  # one cycle, ended by the in-cycle check
    assert scaled == rate_scaled_residual(A @ x - b, np.abs(A.diagonal()), x)
    assert steps <= 8  # an inverse to float32 rounding: a few steps
    assert np.abs(x - x_true).max() <= 1e-7  # the residual bound times the condition (~1e3)


def _convection_diffusion(n: int) -> sp.csc_matrix:
    """A non-symmetric M-matrix (upwind convection plus diffusion on a ring cut open, unit
    diagonal shift), whose incomplete LU without pivoting exists."""
    up = np.full(n - 1, 3.0)
    down = np.full(n - 1, 1.0)
    return sp.diags([-up, np.full(n, 6.0), -down], [-1, 0, 1], format="csc")


@pytest.mark.parametrize("single", [False, True])
def test_the_compiled_factor_applies_superlus_incomplete_lu(single):
    """CompiledFactor's triangular solves apply the same factor as SuperLU's own solve: to
    double rounding for a double factor, and for a float32 factor to float32's rounding of
    SuperLU's float32 arithmetic (the compiled solve accumulates in double); in a permuted
    order it is the factor of the permuted matrix, unpermuted."""
    import scipy.sparse.linalg as spla

    from stickslip.fokker_planck.linear import CompiledFactor, incomplete_lu

    n = 300
    rng = np.random.default_rng(7)
    A = (_convection_diffusion(n) + sp.random(n, n, 0.01, random_state=rng) * 0.1).tocsc()
    order = rng.permutation(n)
    Ap = A[order][:, order].tocsc()
    dtype = np.float32 if single else np.float64
    lu = spla.spilu(
        Ap.astype(dtype), drop_tol=1e-3, fill_factor=10, permc_spec="NATURAL", diag_pivot_thresh=0.0
    )
    fac = CompiledFactor(lu.L, lu.U, lu.perm_r, lu.perm_c)
    assert fac.nnz == lu.L.nnz + lu.U.nnz
    b = rng.random(n)
    ref = lu.solve(b.astype(dtype)).astype(float)
    got = fac.solve(b)
    tol = 1e-5 if single else 1e-12  # float32 / float64 rounding over ~10 entries a row
    assert np.abs(got - ref).max() <= tol * np.abs(ref).max()
    out = fac.solve(b, order)
    want = np.empty(n)
    want[order] = lu.solve(b[order].astype(dtype)).astype(float)
    assert np.abs(out - want).max() <= tol * np.abs(want).max()
    # the package's own entry point gives the same factor
    mine, drop = incomplete_lu(Ap, single=single, compiled=True)
    assert drop == pytest.approx(1e-3) and mine.nnz == fac.nnz
    assert np.array_equal(mine.solve(b), got)


def test_modified_and_classical_gram_schmidt_give_the_same_cycle(monkeypatch):
    """The two orthogonalisations of a GMRES step (GRAM_SCHMIDT) span the same Krylov space:
    one restarted-free cycle on a non-symmetric system reaches the same solution to rounding
    in the same number of steps."""
    from stickslip.fokker_planck import krylov

    n = 120
    A = _convection_diffusion(n).tocsr()
    x_true = np.cos(np.arange(n) / 5.0)
    b = A @ x_true
    out = {}
    for gs in ("classical", "modified"):
        monkeypatch.setattr(krylov, "GRAM_SCHMIDT", gs)
        out[gs] = gmres_cycle(A, b, np.zeros(n), lambda y: y, 1e-13, n)
    assert out["modified"][1] == out["classical"][1]
    # a 1e-13 relative residual and a condition number ~3: the solutions agree to ~1e-12
    assert np.abs(out["modified"][0] - out["classical"][0]).max() <= 1e-11
    assert np.abs(out["modified"][0] - x_true).max() <= 1e-11
