"""Benchmark of the inertial Monte-Carlo kernel on couette-2006: speed, dt convergence, baseline.

Run:  python -m validation.benchmarks.monte_carlo [--quick]

Prints figures, never asserts on time. Writes validation/report/bench_monte_carlo.json.

1. Speed: CPU ns per moving step and CPU cost per stick event of the kernel at V = 1e-3, 1e-2,
   1e-1 (observe = velocity_pdf + slips, no sensor), via ``simulate(scene, threads=2)``; compile
   time (excluded from the timings) reported separately; the 1e5-simulated-second target at
   V = 1e-3 timed end to end (best of a few repeats: the machine may be shared).
2. dt convergence at V = 1e-3: dt = automatic_dt x {4, 2, 1, 1/2, 1/4}, same seeds (paired),
   against the finest: L1 distance of the moving part of P(v) (sum |d density| x width), the stuck
   fraction, the median slip duration (slips at threshold 0, and "resolved" slips of size
   >= S_RESOLVED), with statistical errors from the trajectory-to-trajectory scatter, and the
   observed order from a weighted fit Q(dt) = Q* + C dt^p.
3. The plain fixed-step baseline (:mod:`stickslip.monte_carlo.fixed_step`, semi-implicit Euler through the
   stick phases) on the same problem and observers, its accuracy against the same reference, and
   the wall-time ratio ours/plain at comparable accuracy.
4. A compact table, and the numbers as JSON.

``--breakdown`` runs only the cost breakdown of section 1 (ns per moving step at V = 1e-3,
1e-2, 0.1, the kernel beside the plain loop and beside its figures before issue 22's step work,
:data:`BEFORE_NS`); ``--breakdown --against CHECKOUT`` also measures the kernel of another
checkout of the package (e.g. ``git archive`` of an earlier commit), in fresh processes
alternating with this tree's, each cell the minimum over the rounds. ``--matched V [V ...]`` runs only the matched-accuracy study instead (:func:`matched_study`:
work-precision curves of the kernel and the plain loop at V = 1e-3, 1e-2, 0.1 against the
kernel at auto dt/16), merged into the JSON's ``matched_accuracy`` section, with the figure
``report/work_precision_mc_vs_plain.png``; ``--redraw`` recomputes its ratios and the figure.

Timing convention: ``wall`` is the elapsed time of the parallel run (what a user waits for);
``thread wall`` the sum over trajectories of their thread wall times (burn-in included, as in
``DriveResult.counters['cpu_time']`` and ``DriveResult.ns_per_step``); ``cpu`` is CPU time
(``time.thread_time`` per trajectory thread, or ``time.process_time`` around ``simulate``),
which other processes on a shared machine do not inflate. The load average is printed.

The modules: :mod:`.runs` (the runs of either kernel and their paired comparison, also used by
the peers and ``validation.studies.step_limits``), :mod:`.breakdown`, :mod:`.matched` (the
matched-accuracy study), :mod:`.report` (the JSON report and the matched figure), :mod:`.full`
(the default mode's sections) and :mod:`.cli` (the parser, a function per mode).
"""

from validation.benchmarks.monte_carlo.runs import (  # noqa: F401
    DT_FACTORS,
    EFFECTS,
    OBSERVE,
    PRESET,
    REPORT,
    S_RESOLVED,
    SCALARS,
    TARGET,
    THREADS,
    compare,
    compile_fixed,
    fit_l1_order,
    fit_order,
    metrics_of,
    per_trajectory,
    run,
    scene_for,
)
from validation.benchmarks.monte_carlo.breakdown import (  # noqa: F401
    BEFORE_NS,
    TARGET_NS,
    breakdown,
    breakdown_rows,
)
from validation.benchmarks.monte_carlo.matched import (  # noqa: F401
    MATCHED,
    MATCHED_TRAJECTORIES,
    matched_errors,
    matched_study,
    with_constants,
)
from validation.benchmarks.monte_carlo.report import (  # noqa: F401
    main_matched,
    matched_figure,
    report_lock,
    write_atomic,
)
from validation.benchmarks.monte_carlo.full import run_full  # noqa: F401
