# DualAD main table: rule-based planners with and without the language model on a Hard-55-style
# set, scored in both modes (the README reports R-CLS). The model is GLM-4-Flash as in the
# reference code, with its bare float() parser, so format failures show up as failed jobs.
# Needs: sets/hard55.yaml (see docs/reproducing.md) and ZHIPUAI_API_KEY; lattice-idm and
# pdm-closed must be registered planners (`dualad run --planners` lists the registered ones).
description: "Table 1: planners with / without the LLM on Hard-55 (GLM-4-Flash, faithful parse)"
scenarios: [sets/hard55.yaml]
planners: [log-replay, idm, lattice-idm, pdm-closed]
llms: [none, "zhipu:glm-4-flash"]
encoders: [paper]
modes: [nr, r]
controller: lqr
parse: faithful
cache_mode: use
