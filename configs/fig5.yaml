# yaml-language-server: $schema=../nestedctl.schema.json
# Fig. 5: the same controller as Fig. 4 with nonlinear friction (the Fig. 3 curve), 0.5 Hz.
# The plant input is no longer sinusoidal, its peak about double; F is about 95 %.
name: fig5
description: standard system, nonlinear friction, 0.5 Hz (paper's Fig. 5)
plant:
  friction: {model: stribeck}
reference: {freqs: [0.5]}
systems: [standard]
