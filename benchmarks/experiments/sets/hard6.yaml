dualad_scenario_set: 1
name: hard6
description: 6 hardest of 22 scenarios for idm by r-cls
suite_version: 1.0.0
seed: 0
selection:
  rule: the 6 lowest r-cls scores of idm (no language model); ties by scenario id;
    failed jobs score 0
  planner: idm
  llm: none
  score: r-cls
  count: 6
  selected: 6
  candidates: 22
  results: ../../../results/select-idm
scenarios:
- id: synth-jaywalker-0-00015
  path: synth-jaywalker-0-00015.json
  score: 0.0
- id: synth-waiting_for_pedestrian_to_cross-0-00008
  path: synth-waiting_for_pedestrian_to_cross-0-00008.json
  score: 0.0
- id: synth-pedestrian_behind_parked_vehicle-0-00014
  path: synth-pedestrian_behind_parked_vehicle-0-00014.json
  score: 0.6875
- id: synth-blocked_lane-0-00021
  path: synth-blocked_lane-0-00021.json
  score: 0.7979936602177847
- id: synth-starting_straight_traffic_light_intersection_traversal-0-00002
  path: synth-starting_straight_traffic_light_intersection_traversal-0-00002.json
  score: 0.8854222343312357
- id: synth-changing_lane-0-00012
  path: synth-changing_lane-0-00012.json
  score: 0.9173423567520762
missing: []
