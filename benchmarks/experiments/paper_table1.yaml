# DualAD main table: rule-based planners with and without the language model on a Hard-55-style
# set, scored in R-CLS (reactive agents) as the paper's table. The model is GLM-4-Flash as in
# the reference code, with the paper's settings: its bare float() parser (so answers that are not
# a number fail the job, counted as failed) and provider-default temperature and seed, asked
# every 10 planning steps (1 Hz).
# Needs: sets/hard55.yaml (see docs/reproducing.md) and ZHIPUAI_API_KEY, or a warm cache with
# `--cache-mode only`; lattice-idm and pdm-closed must be registered planners.
description: "Table 1: planners with / without the LLM on Hard-55 (GLM-4-Flash, R-CLS)"
scenarios: [sets/hard55.yaml]
planners: [log-replay, idm, lattice-idm, pdm-closed]
llms: [none, "zhipu:glm-4-flash"]
encoders: [paper]
modes: [r]
controller: lqr
paper_settings: true
parse: faithful
every_n_steps: 10
cache_mode: use
