"""Parameter sweeps on dask.distributed: :func:`run_sweep` (``stickslip sweep``, whose
parser is :mod:`stickslip.cli.sweep`).

A sweep is the Cartesian product of every list-valued key of the ``--set`` overrides
(``V=1e-3,1e-2``, or the ranges ``V=log:1e-4:1e-1:7`` and ``k=lin:0.1:0.9:5``), the last key
varying fastest.  Each point is one task: a Monte-Carlo run of the point's single drive, built
exactly as ``stickslip run`` builds one (:func:`~stickslip.monte_carlo.simulation.simulate_drive`, random streams
from ``SeedSequence(seed, spawn_key=(point index,))``), or a stationary Fokker-Planck solve as in
``stickslip fp`` (:func:`~stickslip.fokker_planck.fp_summary`).  A point's numbers therefore depend
only on the scene, the point and the seed, never on the workers or the order they finish in.

Output folder::

    sweep.json               what was swept (scene, keys, values, solver): a re-run must match it
    points/<index>/summary.json   one per finished or failed point, written atomically
    table.csv, table.parquet      one row per point: its parameters and summary scalars
    sweep.png                     the main scalars against the swept keys

Running the same sweep again skips every point whose summary.json says ``"status": "ok"`` and
recomputes the failed and missing ones.  dask.distributed is imported only here, and only when a
sweep runs on a cluster (the ``distributed`` extra: ``pip install 'stickslip[distributed]'``).

Modules: :mod:`~stickslip.sweeps.plan` (the ``--set`` lists and ranges expanded into points,
validated before any task), :mod:`~stickslip.sweeps.point` (what one task runs),
:mod:`~stickslip.sweeps.dispatch` (the local and dask dispatch), :mod:`~stickslip.sweeps.run`
(the output folder and :func:`run_sweep`) and :mod:`~stickslip.sweeps.table` (the table and its
figure).
"""

from .plan import SweepPlan, plan_sweep, split_sets
from .point import run_point
from .run import SweepOutcome, run_sweep
from .table import plot_sweep, read_table

__all__ = [
    "SweepPlan",
    "SweepOutcome",
    "plan_sweep",
    "run_sweep",
    "run_point",
    "read_table",
    "plot_sweep",
    "split_sets",
]
