"""Check 1: the spectrum of F_f along theta from the Monte Carlo against the Lorentzian.

Convention: two-sided S(q) = D/(a^2 + q^2) (docs/model.md §7; the paper's Eq. 4 is the one-sided
2D/(a^2 + q^2)). F_f is sampled on a uniform angle grid of spacing 0.05/a, whose aliasing makes
the sampled spectrum exceed the Lorentzian by < 0.4 % below q = 60 rad^-1 (derived in
notebooks/02_lorentzian_spectrum.ipynb), so the comparison and the fit stop there.
"""

from __future__ import annotations

import numpy as np

import stickslip as ss
from stickslip.analysis import fit_lorentzian, lorentzian
from validation.suite import CheckResult, check

Q_MIN, Q_MAX = 0.9, 60.0
ALPHA = 1e-3  # family-wise false-alarm rate of the 7 band comparisons


def _bands_record(q, S_runs, D, a, runs, Z, edges) -> CheckResult:
    """The spectrum over the Lorentzian in 7 log bands, judged in standard errors."""
    worst, ratios = 0.0, []
    for lo, hi in zip(edges[:-1], edges[1:]):
        sel = (q >= lo) & (q < hi)
        per_run = (S_runs[:, sel] / lorentzian(q[sel], D, a)).mean(axis=1)
        mu, err = per_run.mean(), per_run.std(ddof=1) / np.sqrt(runs)
        ratios.append(float(mu))
        worst = max(worst, abs(mu - 1) / err)
    return CheckResult(
        "lorentzian_spectrum_bands",
        worst <= Z,
        float(worst),
        0.0,
        Z,
        f"MC two-sided spectrum of F_f along theta / D/(a^2+q^2), averaged in 7 log bands of "
        f"q in [{Q_MIN}, {Q_MAX}] 1/rad, {runs} independent runs at V = 0.01; measured = largest "
        f"|ratio - 1| in standard errors (band ratios {np.round(ratios, 4).tolist()})",
        f"Student-t quantile for {runs - 1} degrees of freedom (standard error from the run "
        f"scatter), Bonferroni over 7 bands: family-wise false alarm {ALPHA:g}; aliasing of the "
        f"0.05/a grid adds < 0.4 % below q = 60",
        details={"band_edges": edges, "band_ratios": ratios},
    )


def _fit_records(q, S_runs, D, a, runs, Z) -> list:
    """D and a from per-run Lorentzian fits against the scene's values."""
    out = []
    fit = (q >= Q_MIN) & (q <= Q_MAX)
    est = np.array([fit_lorentzian(q[fit], s[fit], (D, a)) for s in S_runs])
    mean, err = est.mean(0), est.std(0, ddof=1) / np.sqrt(runs)
    for i, (name, true) in enumerate((("D", D), ("a", a))):
        dev = abs(mean[i] - true)
        out.append(
            CheckResult(
                f"lorentzian_fit_recovers_{name}",
                bool(dev <= Z * err[i]),
                float(mean[i]),
                true,
                float(Z * err[i]),
                f"{name} from a Lorentzian fit (IRLS, relative weights) of each run's spectrum over "
                f"q in [{Q_MIN}, {Q_MAX}], mean over {runs} runs",
                f"{Z:.2f} standard errors of the mean of the per-run fits (Student-t, false alarm "
                f"{ALPHA / 7:.1e}; run-to-run scatter, since the fit's own covariance underestimates "
                f"it: neighbouring Welch bins are correlated)",
            )
        )
    return out


def _spectrum_figure(size, q, S_runs, D, a, runs):
    """The mean spectrum with the Lorentzian (two-sided convention); returns the PNG path."""
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(5.5, 4.2))
    m = q > 0
    ax.loglog(q[m], S_runs.mean(0)[m], ".", ms=2, label=f"Monte Carlo, mean of {runs} runs")
    ax.loglog(q[m], lorentzian(q[m], D, a), "k-", label="$D/(a^2+q^2)$")
    ax.axvline(Q_MAX, color="gray", ls=":", label="fit range end")
    ax.set_xlabel("q (1/rad)")
    ax.set_ylabel("two-sided S(q) (N$^2$m$^2$ rad)")
    ax.legend(fontsize=8)
    fig.tight_layout()
    path = size.out / "lorentzian_spectrum.png"
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return path


@check
def check_lorentzian_spectrum(size):
    runs = size.pick(16, 32)
    scene = ss.load_scene(
        "couette-2006",
        {
            "effects": "inertia,friction,brownian,confinement,stick",
            "observe": "spectrum",
            "V": ",".join(["0.01"] * runs),
            "trajectories": 1,
            "duration": size.pick(8000.0, 30000.0),
        },
    )
    D, a = scene.parameters["D"], scene.parameters["a"]
    res = ss.simulate(scene, threads=2)
    spectra = [r.force_spectrum() for r in res.runs]
    q = spectra[0][0]
    S_runs = np.array([s[1] for s in spectra])
    out = []

    edges = np.geomspace(Q_MIN, Q_MAX, 8)
    # the standard error comes from `runs` runs, so the statistic is Student-t with runs - 1
    # degrees of freedom; Bonferroni over the 7 bands
    from scipy import stats

    Z = float(stats.t.ppf(1 - ALPHA / (2 * 7), runs - 1))
    out.append(_bands_record(q, S_runs, D, a, runs, Z, edges))
    out += _fit_records(q, S_runs, D, a, runs, Z)
    path = _spectrum_figure(size, q, S_runs, D, a, runs)
    for r in out:
        r.figures.append(str(path))
    return out
