"""The validation suite's checks, one topic a module; each registers its functions with
:func:`validation.suite.check`, and the suite imports them through its ``CHECK_MODULES`` table."""
