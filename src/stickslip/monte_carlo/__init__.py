"""Monte-Carlo integrator of the stick-slip model: the plate's equation of motion with the
Brownian random friction and the stick rule, compiled with numba from the scene's effects.

Modules, one concept each:

* :mod:`.simulation`: the driver — :class:`Problem` (a scene at one drive velocity), seeding
  (``SeedSequence``), trajectories over threads, :func:`simulate` and :func:`simulate_drive`;
* :mod:`.effects`: the physics as small objects (inertia, friction, Brownian force, confinement,
  stick rule), each saying what it adds to the compiled step;
* :mod:`.kernels`: the kernel for a scene, built once from its effects and observers;
* :mod:`.observers`: what the scene asks to measure (histograms, slips, force samples, sensor);
* :mod:`.kernel_cache`: the on-disk cache of compiled kernels shared by processes;
* :mod:`.numpy_replica`: a pure-numpy replica of the kernels, step for step, for the tests;
* :mod:`.fixed_step`: the plain fixed-step loop, the peer the integrator is measured against;
* :mod:`.elementary`: elementary functions whose rounding the package controls (``log1p``).

The names below load on first use, so that ``stickslip cache`` and scene handling do not import
numba.
"""

from ..lazy import lazy_attributes

_LAZY = {
    **dict.fromkeys(
        ("Problem", "simulate", "simulate_drive", "run_trajectory", "compile_kernel"), "simulation"
    ),
}


__getattr__ = lazy_attributes(__name__, _LAZY)


__all__ = ["Problem", "compile_kernel", "run_trajectory", "simulate", "simulate_drive"]
