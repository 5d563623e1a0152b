# yaml-language-server: $schema=../nestedctl.schema.json
# The actuator limit: the largest amplifier limit u_max at which the figure of merit F has dropped by
# 1 point from the same loop without a limit (the unlimited twins are simulated beside the runs and
# are not listed in runs.csv). The plant and friction of configs/table2.yaml, two frequencies, a few
# limits: a run of a few seconds. actuator_limit.csv / .md hold the limits.
name: actuator-limit
description: >-
  Over a swept actuator.u_max (V), the largest limit at which F has dropped by 1 point from the
  unlimited loop, per system and frequency (the table2 plant and friction).
plant:
  alpha: 1.3
  beta: 1.3
  friction: {model: stribeck, Fc: 0.0, Fs: 0.584, vs: 0.162, delta: 4.2, sigma: 0.62, sign: sat, dv: 0.0108}
design:
  ts: 1.0
  tsv: 0.25
actuator:
  u_max: [4.0, 2.0, 1.2, 1.0, 0.8, 0.6]
reference:
  amplitude: 0.05
  freqs: [0.5, 1.5]
systems: [standard, nested-reduced]
simulation:
  step: 1.0e-3
