"""Building blocks of the planners, not planners themselves (``planners/`` lists planners).

- ``route``: route search and the lane-chain centreline (nuPlan's breadth-first search);
- ``bezier``, ``frenet_sampling``, ``frenetix_feasibility``, ``frenetix_cost``: the
  Frenetix-style sampler's curves, sample layout, checks and costs;
- ``pdm_scorer``: PDM-Closed's proposal scorer (tuplan_garage's PDMScorer).
"""
