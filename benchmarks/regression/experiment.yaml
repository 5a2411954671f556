# The regression job: every registered planner, bare and with the rule-based advisor, in both
# modes, on the committed scenes of ./scenarios. `.ci/run` replays it offline from ./cache.jsonl
# (`make regression`) and compares it with ./baseline, so a change that moves any score fails
# CI; `make baseline` re-records both on purpose (docs/reproducing.md).
# The embedded local model belongs in this grid too (`llms: [none, rules, local]`; about 120
# answers, a minute or two on an idle 2-core machine); add it here and run `make baseline` on a
# quiet machine: the recorder then exports its answers to cache.jsonl and the replay reads them.
description: "Regression job: all planners x (none, rules) x (nr, r) on the committed scenes"
scenarios: [scenarios]
llms: [none, rules]
encoders: [paper]
modes: [nr, r]
controller: lqr
parse: robust
workers: 2
