# The same comparison on the Super-Hard-24-style set (the 24 worst scenarios of pdm-closed),
# the second column of the paper's table (R-CLS), with the paper's model settings.
description: "Table 1, Super-Hard-24 column: planners with / without the LLM (R-CLS)"
scenarios: [sets/superhard24.yaml]
planners: [log-replay, idm, lattice-idm, pdm-closed]
llms: [none, "zhipu:glm-4-flash"]
encoders: [paper]
modes: [r]
controller: lqr
paper_settings: true
parse: faithful
every_n_steps: 10
