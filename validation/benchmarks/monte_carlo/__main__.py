"""``python -m validation.benchmarks.monte_carlo``: :func:`validation.benchmarks.monte_carlo.cli.main`."""

import sys

from validation.benchmarks.monte_carlo.cli import main

sys.exit(main())
