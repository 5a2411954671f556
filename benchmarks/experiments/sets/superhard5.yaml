dualad_scenario_set: 1
name: superhard5
description: 5 hardest of 22 scenarios for pdm-closed by nr-cls
suite_version: 1.0.0
seed: 0
selection:
  rule: the 5 lowest nr-cls scores of pdm-closed (no language model); ties by scenario
    id; failed jobs score 0
  planner: pdm-closed
  llm: none
  score: nr-cls
  count: 5
  selected: 5
  candidates: 22
  results: ../../../results/select-pdm
scenarios:
- id: synth-cyclist_merging-0-00019
  path: synth-cyclist_merging-0-00019.json
  score: 0.0
- id: synth-lead_vehicle_hard_braking-0-00017
  path: synth-lead_vehicle_hard_braking-0-00017.json
  score: 0.0
- id: synth-traversing_pickup_dropoff-0-00007
  path: synth-traversing_pickup_dropoff-0-00007.json
  score: 0.0
- id: synth-red_light_runner-0-00020
  path: synth-red_light_runner-0-00020.json
  score: 0.6875
- id: synth-stopping_with_lead-0-00003
  path: synth-stopping_with_lead-0-00003.json
  score: 0.6875
missing: []
