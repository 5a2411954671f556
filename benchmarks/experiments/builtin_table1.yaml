# The paper's Table I layout on the built-in suite, offline: two hard sets picked with
# `dualad select-hard` (hard6: the 6 lowest R-CLS of IDM; superhard5: the 5 lowest NR-CLS of
# PDM-Closed), the bare planners and the rule-based advisor, both modes. See docs/reproducing.md.
description: "Table I layout on the built-in suite: hard6 | superhard5, with / without the rules advisor"
scenarios: [sets/hard6.yaml, sets/superhard5.yaml]
planners: [log-replay, idm, pdm-closed]
llms: [none, rules]
encoders: [paper]
modes: [nr, r]
controller: lqr
parse: robust
