"""The validation of stickslip: checks, benchmarks and studies, run from the repository root.

- :mod:`validation.suite` -- the validation suite (``python -m validation.suite [--quick]``):
  runs the check modules of its ``CHECK_MODULES`` table and writes ``report/results.json`` and
  ``report/report.md``;
- :mod:`validation.checks` -- the suite's checks of the two solvers against exact results,
  limits, each other and the paper's claims, one topic a module;
- :mod:`validation.benchmarks` -- what the code costs: each module a benchmark script
  (``python -m validation.benchmarks.monte_carlo``), ``python -m validation.benchmarks`` all of
  them (``make bench``), :mod:`~validation.benchmarks.peers` the suite's comparison with other
  packages, :mod:`~validation.benchmarks.benchlib` what the scripts share;
- :mod:`validation.studies` -- longer measurements behind a choice of the code (the step
  limits, the fit's coverage, the slip statistics' convergence in dt), run by hand.

Everything imports as ``validation.*``: the repository root must be on the path, as it is for
``python -m`` run from the root and for pytest (``pythonpath`` in pyproject.toml).
"""

from pathlib import Path

#: the repository root (the folder holding ``validation/`` and ``src/``)
ROOT = Path(__file__).resolve().parent.parent
#: where the suite and the benchmarks write their reports unless told otherwise
REPORT_DIR = ROOT / "validation" / "report"
