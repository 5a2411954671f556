"""dualad: closed-loop benchmark for dual-layer driving planners (DualAD), scored with nuPlan's CLS."""

__version__ = "0.1.0"
