"""The closed-loop simulator: rollout loop, ego controllers, background agents."""
