"""Work-precision: what accuracy costs in time (issue 5), for the Monte Carlo and the Fokker-Planck.

Checks ``work_precision_abbm`` and ``work_precision_couette`` (the ``peer_*`` checks of
:mod:`validation.benchmarks.peers` build on them). Section ``work_precision`` of ``results.json``::

    {"monte_carlo":   [{"scene", "quantity", "sweep", "error", "sampling_error", "wall_time",
                        "cpu_time", "dt", "samples", "simulated_s", ...}],
     "fokker_planck": [{"scene", "quantity", "error", "wall_time", "cpu_time", "memory",
                        "unknowns", "grid", ...}],
     "orders":  [{"scene", "method", "quantity", "sweep", "slope", "band", ...}],
     "targets": [{"scene", "quantity", "target", "mc_wall", "fp_wall", "first"}],
     "targets_by_form": [the same for each full-model FP form alone, with "fp_form"],
     "targets_resolved": [{"scene", "quantity", "target", "reference_error", "resolved",
                           "mc_cpu", "mc_dt_factor", "mc_simulated_s", "mc_extrapolated",
                           "mc_cpu_measured", "fp_cpu", "fp_grid", "mc_over_fp_cpu",
                           "first"}],
     "mc_cost_models": [{"scene", "quantity", "dt_factor", "bias", "c", "cpu_per_s", ...}],
     "references": {scene: what the errors are measured against}}

Quantities: ``pdf_L1`` = sum over the logarithmic velocity bins of |density - reference| x width,
plus the two atoms below v_min and above v_max (the stuck atom is the separate quantity
``stuck_fraction``, absolute error); ``median_T`` = relative error of the median slip duration
(couette: slips of size >= 1e-4 rad, the experiment's angle resolution, as in
validation.benchmarks.monte_carlo). Couette only (issue 21's measures): ``pdf_worst_bin`` = the
largest |P(v) / reference - 1| over the bins from 1e-6 rad/s to the one above which 1 % of the moving
time lies, ``pdf_far_tail`` = the same over the bins beyond, both on the Monte Carlo's bins (10
a decade), the bins chosen once by independent fine-dt runs (``MonteCarloReference.bulk``).

Monte Carlo errors are split in two sweeps: ``dt`` (large fixed simulated time, the time-step
bias) and ``samples`` (fixed dt, simulated time x 4 per level, several independent seeds per
level: the sampling error, whose scatter over the seeds gives ``sampling_error``). ``samples`` is
the simulated time in units of the velocity correlation time (gamma/k for abbm, the mean
stick-slip period for couette): the number of roughly independent samples.

Timing: ``wall_time`` is elapsed (perf_counter) around the solve, compile time excluded (each
kernel is compiled by a warm-up run first); ``cpu_time`` is ``time.process_time`` of the process
around the same call (2 threads for the Monte Carlo: cpu may exceed wall). The machine is
shared, so CPU time is the figure that other processes do not inflate. Fokker-Planck solves run
in a fresh subprocess each, so that ``memory`` (peak resident set minus the resident set after
the imports, MB) belongs to that solve alone.

References: abbm, the exact Gamma law (stuck fraction exactly 0; the median slip duration has no
converged reference -- at the automatic threshold it is set by the step, ~ dt^1, shown as such);
couette-2006 at V = 0.01: for ``pdf_L1``, ``stuck_fraction`` and ``median_T`` a long fine-dt
Monte Carlo run; for the two worst-bin measures the Hermite form extrapolated to zero cell size
from its three finest ``fp.refine`` levels (``fp_reference``: its own error estimated, checked
against independent fine-dt runs). A target below 1 / RESOLVED_SHARE times the reference's own
error is "not resolved" (docs/validation.md).

The modules: :mod:`.settings` (scenes, bands, targets, levels; the shared section and cache),
:mod:`.measures` (L1, worst bin, far tail, scatter, slopes, observed order), :mod:`.sweeps` (the
Monte-Carlo and Fokker-Planck runs of cost against error), :mod:`.reference` (couette's
references, the extrapolated Hermite form among them), :mod:`.targets` (the cost models and the
target tables), :mod:`.figures`, :mod:`.records` (the order rows) and the two checks,
:mod:`.abbm` and :mod:`.couette` (importing this package registers both, in that order).
"""

# a CHECK_MODULES entry exposes the suite's registrar
from validation.suite import check  # noqa: F401
from validation.checks.work_precision.settings import (  # noqa: F401
    _CACHE,
    ABBM,
    AGREEMENT_ALPHA,
    BIN_QUANTITIES,
    COUETTE,
    COUETTE_OVER,
    DT_BAND,
    EXTRA_MODES,
    FP_FORMS,
    FP_LABELS,
    HERMITE_REFINE,
    MC_DURATIONS,
    MC_FACTORS_FULL,
    MC_FACTORS_QUICK,
    MC_SEEDS,
    MOVING_SHARE,
    P_CLIP,
    RESOLVED_SHARE,
    S_RESOLVED,
    SAMPLING_BAND,
    SECTION,
    TARGETS,
    THREADS,
    TRUNCATION_REFINE,
    V_MIN_BINS,
    XU_REFINE,
)
from validation.checks.work_precision.measures import (  # noqa: F401
    bin_errors,
    bin_masks,
    errors_of,
    gamma_reference,
    observed_order,
    pdf_l1,
    sampling_scatter,
    slope,
    worst_rel,
)
from validation.checks.work_precision.sweeps import (  # noqa: F401
    dt_sweep,
    fp_solve,
    fp_sweep,
    mc_matrix,
    mc_row,
    mc_run,
    sample_sweep,
    scene,
)
from validation.checks.work_precision.targets import (  # noqa: F401
    cost_to_reach,
    first_to_target,
    mc_bin_model,
    mc_cost_model,
    mc_model_cost,
    resolved_targets_table,
    resolves,
    targets_table,
)
from validation.checks.work_precision.figures import CLOCKS, figure  # noqa: F401
from validation.checks.work_precision.records import order_record, order_row  # noqa: F401
from validation.checks.work_precision.reference import (  # noqa: F401
    couette_mc_reference,
    couette_reference,
    fp_reference,
)
from validation.checks.work_precision.abbm import abbm_study, work_precision_abbm  # noqa: F401
from validation.checks.work_precision.couette import (  # noqa: F401
    couette_bins,
    couette_study,
    work_precision_couette,
)
