"""The work-precision study's settings: scenes, bands, targets, sweep levels, and the
shared ``results.json`` section and per-process cache."""

from __future__ import annotations

THREADS = 2
COUETTE = "couette-2006"
COUETTE_OVER = {
    "effects": "inertia,friction,brownian,confinement,stick",
    "observe": "velocity_pdf,slips",
    "V": 0.01,
}
ABBM = "abbm"
#: slips smaller than this (rad) are below the experiment's angle resolution
S_RESOLVED = 1e-4
#: observed-order bands (see the reasons in the checks)
SAMPLING_BAND = (-0.65, -0.35)
DT_BAND = (0.5, 2.5)
TARGETS = (0.3, 0.1, 0.03, 0.02, 0.01, 0.003, 0.001)
#: the full model's Fokker-Planck forms swept (by their grid["coords"] name, so each sweep
#: refines that form's own automatic grid) and their labels
FP_FORMS = ("xu", "hermite")
FP_LABELS = {"xu": "(v, x, u) finite volumes", "hermite": "Hermite in f"}
#: the worst-bin measures: bins from this velocity (rad/s) up to this share of the moving time
V_MIN_BINS = 1e-6
MOVING_SHARE = 0.99
#: a target is judged only where the reference's own error is at most this share of it, so an
#: error measured at the target is the judged run's to within a third
RESOLVED_SHARE = 1.0 / 3.0
#: the observed order of the Fokker-Planck reference's levels is used within this band (first
#: order upwind to the second-order corrected transport); outside it the check fails
P_CLIP = (0.5, 3.0)
#: the Monte-Carlo matrix's time-step factors (dt = automatic x factor): from the automatic
#: step, whose small-v bias is ~10 %, down to where the bias is below the sampling noise
MC_FACTORS_QUICK = (1.0, 0.5, 0.25, 0.125)
MC_FACTORS_FULL = (1.0, 0.5, 0.25, 0.125, 0.0625)
#: its simulated times (s) per run (quick, full) and independent seeds per level
MC_DURATIONS = ((2.5e4, 1e5, 4e5), (2.5e4, 1e5, 4e5, 1.6e6))
MC_SEEDS = (2, 3)
#: the Hermite levels (fp.refine) of the quick and the full sweeps; the three finest make the
#: reference of the worst-bin measures, the extra modes at refine 1 its truncation check
HERMITE_REFINE = ((0.33, 0.5, 0.71, 1.0, 1.41), (0.33, 0.5, 0.71, 1.0, 1.41, 2.0))
XU_REFINE = ((0.33, 0.5, 0.71, 1.0), (0.33, 0.5, 0.71, 1.0, 1.41, 2.0))
#: the reference's truncation check: this many more Hermite modes, at this fp.refine
EXTRA_MODES = 2
TRUNCATION_REFINE = 1.0
#: false-alarm rate of the Fokker-Planck reference's test against the independent runs
AGREEMENT_ALPHA = 1e-3

SECTION: dict = {
    "monte_carlo": [],
    "fokker_planck": [],
    "orders": [],
    "targets": [],
    "targets_by_form": [],
    "targets_resolved": [],
    "references": {},
    "figures": [],
}


#: the worst-bin measures by name, and their panel titles
BIN_QUANTITIES = {
    "pdf_worst_bin": "P(v): worst bin over the 99 % range (rel.)",
    "pdf_far_tail": "P(v): worst bin of the far tail (rel.)",
}

#: the studies' results, computed once per process and mode (peers reuse them)
_CACHE: dict = {}
