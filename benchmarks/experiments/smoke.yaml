# Offline smoke run on the built-in suite: the bare planners and the rule-based advisor in both
# encoders, both modes. No network, no API key; a few minutes on one core.
description: "Smoke: idm and log-replay, with and without the rule-based advisor, built-in suite"
planners: [idm, log-replay]
llms: [none, rules]
encoders: [paper, raw]
modes: [nr, r]
controller: lqr
parse: robust
