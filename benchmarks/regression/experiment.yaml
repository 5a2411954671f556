# The regression job: every registered planner, bare, with the rule-based advisor and with the
# embedded local model, in both modes, on the committed scenes of ./scenarios. `.ci/run` replays
# it offline from ./cache.jsonl (the local model's answers; `make regression`) and compares it
# with ./baseline, so a change that moves any score fails CI; `make baseline` re-records both on
# purpose (docs/reproducing.md).
description: "Regression job: all planners x (none, rules, local) x (nr, r) on the committed scenes"
scenarios: [scenarios]
llms: [none, rules, local]
encoders: [paper]
modes: [nr, r]
controller: lqr
parse: robust
workers: 2
