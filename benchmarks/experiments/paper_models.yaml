# Stronger vs weaker language models behind the same planner (DualAD = Lattice-IDM + LLM):
# GPT-4o (the paper's stronger model), GLM-4-Flash (the weaker, free one), the embedded local
# model (SmolLM2-135M, offline) and the rule-based reference advisor (no model at all).
description: "Stronger vs weaker models: GPT-4o, GLM-4-Flash, local SmolLM2, rules"
scenarios: [sets/hard55.yaml]
planners: [lattice-idm]
llms: [none, "openai:gpt-4o-2024-08-06", "zhipu:glm-4-flash", local, rules]
encoders: [paper]
modes: [r]
controller: lqr
parse: faithful
