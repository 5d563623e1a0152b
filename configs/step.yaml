# yaml-language-server: $schema=../nestedctl.schema.json
# The four systems' responses to a 5 cm step at t = 0.5 s on the Table II plant: F and P over the
# window from the step to the end (writes responses.png beside each run's plot with nestedctl simulate).
name: step
description: >-
  A 5 cm step of the reference at t = 0.5 s, the Table II friction curve; F and P from the step on.
plant:
  friction: {model: stribeck, Fc: 0.0, Fs: 0.584, vs: 0.162, delta: 4.2, sigma: 0.62, sign: sat, dv: 0.0108}
reference: {signal: step, amplitude: 0.05, start: 0.5}
simulation: {duration: 5}
