"""Building blocks of the planners, not planners themselves (``planners/`` lists planners).

- ``route``: route search and the lane-chain centreline (nuPlan's breadth-first search);
- ``bezier``, ``frenet_sampling``, ``frenetix_feasibility``, ``frenetix_cost``: the
  Frenetix-style sampler's curves, sample layout, checks and costs;
- ``pdm_scorer``: PDM-Closed's proposal scorer (tuplan_garage's PDMScorer); ``pdm_route``: its
  iteration-0 route correction;
- ``*_kernel(s)``: the compiled (numba) inner loops of one planner each (``idm_kernel``,
  ``frenetix_kernel``, ``lattice_kernel``, ``pdm_kernels``, ``pdm_lqr_kernel``), each bit for bit
  the numpy code it replaced (their ``tests/planners/test_*_kernel*.py``).
"""
