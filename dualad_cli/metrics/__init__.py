"""The nuPlan closed-loop score: one module per metric family, combined in ``score``.

config (ScoreConfig), context (MetricContext, MetricResult), lanes (B.0 lane assignment),
collisions, drivable, direction, progress, ttc, speed_limit, comfort, boxes (box overlap),
score (registry, combination, aggregation; entry point ``score_rollout``).
"""
