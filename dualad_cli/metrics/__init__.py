"""The nuPlan closed-loop score: one module per metric family, combined in ``score``."""
