# The same comparison on the Super-Hard-24-style set (the 24 worst scenarios of pdm-closed).
description: "Table 1, Super-Hard-24 column: planners with / without the LLM"
scenarios: [sets/superhard24.yaml]
planners: [log-replay, idm, lattice-idm, pdm-closed]
llms: [none, "zhipu:glm-4-flash"]
encoders: [paper]
modes: [nr, r]
controller: lqr
parse: faithful
