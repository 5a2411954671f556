# Stronger vs weaker language models behind the same planner (DualAD = Lattice-IDM + LLM):
# GPT-4o (the paper's stronger model) and GLM-4-Flash (the weaker, free one), against the bare
# planner and the rule-based reference advisor (the cap mechanism without a model). Paper
# settings: faithful parsing, provider-default sampling, every 10 steps.
description: "Stronger vs weaker models: GPT-4o vs GLM-4-Flash behind Lattice-IDM (R-CLS)"
scenarios: [sets/hard55.yaml]
planners: [lattice-idm]
llms: [none, "openai:gpt-4o-2024-08-06", "zhipu:glm-4-flash", rules]
encoders: [paper]
modes: [r]
controller: lqr
paper_settings: true
parse: faithful
every_n_steps: 10
