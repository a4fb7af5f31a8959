"""The fit's uncertainties: the covariance of the ln(parameters) by each standard-error
formula (:data:`ERROR_METHODS`), computed once from the weighted Jacobian's linearisation, and
whether each parameter is determined by the signal (:func:`determined`)."""

from __future__ import annotations

import math

import numpy as np

__all__ = [
    "ERROR_METHODS",
    "ERROR_METHOD",
    "UNDETERMINED_RELATIVE_ERROR",
    "error_variants",
    "determined",
]


#: The standard-error formulas the fit computes (``fit.json`` "errors"), by name.
ERROR_METHODS = {
    "sandwich": "(J'WJ)^-1 J'W S W J (J'WJ)^-1, S the batch-means covariance of the simulated "
    "statistics at the estimate scaled to the signal's length, times "
    "(1 + signal s / simulated s) for the simulation's own noise",
    "sandwich+jacobian": "the sandwich with the finite-difference Jacobian's simulation noise "
    "added to its middle: J'W S W J + E[dJ'W z z'W dJ], the expectation "
    "over the residual z (covariance W S W) of the paired differences' "
    "batch-means covariance",
    "sandwich+jacobian_observed": "as sandwich+jacobian with the observed last residual z in "
    "place of its expectation",
    "sandwich+jacobian_debiased": "as sandwich+jacobian with the noise's expected share "
    "removed from J'WJ (kept as it is when that would leave it "
    "not positive definite)",
}
#: The formula whose errors ``fit.json`` states (chosen by the coverage, docs/measured_data.md).
ERROR_METHOD = "sandwich+jacobian"
#: A parameter whose stated relative error exceeds this is reported as not determined.
UNDETERMINED_RELATIVE_ERROR = 0.5


def error_variants(Jw, cov_sw, dw, c, z) -> dict:
    """Covariances of the ln(parameters) by each of :data:`ERROR_METHODS`, and the pieces of
    the linearisation the fit uses again: (J'WJ)^+ (``"Ainv"``), the finite differences'
    noise share of J'WJ (``"noise_A"``) and the weighted Jacobian's SVD (``"singular_values"``,
    ``"vt"``; ``"weakest"`` its last right singular vector).

    ``Jw`` (statistics, parameters) is the weighted Jacobian, ``cov_sw`` the weighted
    covariance of the residual z = W (data - model), ``dw`` (parameters, batches,
    statistics) the weighted batch deviations of the finite differences / step, ``c`` their
    batch-means factor (the covariance of a pooled difference is c sum over batches).
    """
    A = Jw.T @ Jw
    Ainv = np.linalg.pinv(A)
    M = Jw.T @ cov_sw @ Jw
    noise_A = c * np.einsum("ibk,jbk->ij", dw, dw)
    n_exp = c * np.einsum("ibk,kl,jbl->ij", dw, cov_sw, dw)
    y = np.einsum("ibk,k->ib", dw, z)
    n_obs = c * (y @ y.T)
    Ac = A - noise_A
    Acinv = np.linalg.inv(Ac) if np.all(np.linalg.eigvalsh(Ac) > 0) else Ainv
    cov = {
        "sandwich": Ainv @ M @ Ainv,
        "sandwich+jacobian": Ainv @ (M + n_exp) @ Ainv,
        "sandwich+jacobian_observed": Ainv @ (M + n_obs) @ Ainv,
        "sandwich+jacobian_debiased": Acinv @ (M + n_exp) @ Acinv,
    }
    _, sv, vt = np.linalg.svd(Jw, full_matrices=False)
    return {
        "covariances": cov,
        "singular_values": sv.tolist(),
        "weakest": vt[-1].tolist(),
        "vt": vt,
        "Ainv": Ainv,
        "noise_A": noise_A,
    }


def determined(fitted, su, noise_share, singular_values, vt) -> dict:
    """Per fitted parameter: ``determined`` (bool) and, when not, ``why`` — a stated relative
    error above :data:`UNDETERMINED_RELATIVE_ERROR`, a response of the statistics within the
    simulation's noise (finite differences' noise share of J'WJ >= 1), or a large share of the
    weighted Jacobian's weakest singular direction when that direction is known to worse than
    the same 50 % (1 / singular value in ln units).

    ``su`` are the stated errors of ln(parameters), ``noise_share`` the diagonal of J'WJ's
    noise share, ``singular_values`` and ``vt`` the weighted Jacobian's SVD
    (``numpy.linalg.svd(Jw, full_matrices=False)[1:]``).
    """
    sv = np.asarray(singular_values)
    weak = 1.0 / sv[-1] if sv[-1] > 0 else math.inf
    out = {}
    for j, p in enumerate(fitted):
        why = []
        if su[j] > UNDETERMINED_RELATIVE_ERROR:
            why.append(f"stated relative error {su[j]:.1%} > {UNDETERMINED_RELATIVE_ERROR:.0%}")
        if noise_share[j] >= 1.0:
            why.append(
                f"the statistics' response to {p} is within the simulation's noise "
                f"(noise share of J'WJ {noise_share[j]:.2f})"
            )
        if weak > UNDETERMINED_RELATIVE_ERROR and abs(vt[-1, j]) > 0.5:
            why.append(
                f"{p} is {abs(vt[-1, j]):.0%} of the weighted Jacobian's weakest "
                f"direction, known only to {weak:.2f} in ln units"
            )
        out[p] = {"determined": not why} | ({"why": "; ".join(why)} if why else {})
    return out
