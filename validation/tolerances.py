"""Allowances for the Fokker-Planck grid error in P(v), shared by the validation checks and the
tests that compare a Fokker-Planck solution with a Monte-Carlo reference (relative, over the range
holding 99 % of the moving time, on top of the reference's statistical bound).

Each is the largest error measured at that grid plus the references' own time-step error; the
measurements are in docs/fokker_planck.md ("Tolerances") and docs/fokker_planck_hermite.md.
"""

#: (v, x, u) finite volumes at the automatic grid: its measured errors (k = 0.12 excepted)
PDF_GRID_TOL = 0.15
#: (v, x, u) at ``fp.refine = 2``: its measured errors plus the references' dt error
PDF_GRID_TOL_REFINED = 0.08
#: 2-D (v, u) form (a = 0) at its automatic grid, limited v correction on
PDF_GRID_TOL_2D = 0.10
#: Hermite form at its automatic grid, against dt/16 references (their own dt error included)
PDF_GRID_TOL_HERMITE = 0.05
