# Text-encoder ablation: the paper's encoder (Frenet positions + qualitative phrases) against the
# raw ego-frame state, same model and planner. DualAD ran it on 10 Super-Hard-24 scenarios
# (ablation10_tokens.txt); sets/ablation10.yaml is built with `select-hard --from-ids` for nuPlan
# users, or with `select-hard --planner pdm-closed --count 10` on a generated suite.
description: "Encoder ablation: paper encoder vs raw state (GPT-4o, R-CLS)"
scenarios: [sets/ablation10.yaml]
planners: [lattice-idm]
llms: [none, "openai:gpt-4o-2024-08-06"]
encoders: [paper, raw]
modes: [r]
controller: lqr
paper_settings: true
parse: faithful
every_n_steps: 10
