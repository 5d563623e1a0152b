# yaml-language-server: $schema=../nestedctl.schema.json
# Fig. 8: the nested system with the full-order observer, nonlinear friction, 0.5 Hz.
# F = 99.92 % and a peak error five times smaller than Fig. 5's.
name: fig8
description: nested system with full-order observer, nonlinear friction, 0.5 Hz (paper's Fig. 8)
plant:
  friction: {model: stribeck}
reference: {freqs: [0.5]}
systems: [nested-observer]
