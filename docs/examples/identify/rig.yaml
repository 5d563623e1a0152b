# yaml-language-server: $schema=../../../nestedctl.schema.json
# The worked example of docs/identify.md: a belt-less cart rig as its lab knows it before identifying it.
# The controller that ran is known (its design model, 1 ms sampling, 10 um encoder, differenced velocity,
# 6 V amplifier); the plant's values below are only starting guesses (the design model's, and a friction
# curve drawn by eye). nestedctl identify finds the rig's own from the logs beside this file.
name: rig
description: >-
  A cart rig under a digital controller, as known before identification: the plant's alpha, beta and
  friction curve are starting guesses for nestedctl identify.
plant:
  alpha: 1.3        # viscous term (1/s): the friction model's sigma is null, so alpha is the viscous slope
  beta: 1.3         # input gain (m/s^2 per V)
  friction: {model: stribeck, Fc: 0.05, Fs: 0.3, vs: 0.1, delta: 2.0, sigma: null, sign: sat, dv: 0.01}
model: {alpha: 1.3, beta: 1.3}   # the design model the rig's controller was designed from
design: {ts: 1.0, tsv: 0.25}
reference: {amplitude: 0.05, freqs: [0.5, 1.0]}
systems: [standard, nested-reduced]
controller: {sample_period: 0.001}
actuator: {u_max: 6.0}
sensors: {position_resolution: 1.0e-5, velocity: difference}
