"""Benchmarks: each module a script that prints numbers and asserts nothing
(``python -m validation.benchmarks.NAME``, from the repository root); ``python -m
validation.benchmarks`` runs them all (``make bench``). :mod:`.peers` holds the suite's
comparisons with other packages, :mod:`.benchlib` what the scripts share."""
