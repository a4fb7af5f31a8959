"""Studies behind choices of the code, run by hand (``python -m validation.studies.NAME``, from
the repository root); :mod:`.slip_convergence` also gives the suite its ``slip_quantiles_dt16``
check."""
