# yaml-language-server: $schema=../nestedctl.schema.json
# What a digital controller costs the paper's design: the four systems under a controller sampled at
# T = 0.5 ms ... 20 ms, each discretization method, with and without a one-sample computation delay,
# on the Table II plant (configs/table2.yaml's friction curve). Each sampled run is compared with the
# same loop under the continuous controller (sampling.csv: the T at which F has lost 0.1 and 1 point).
name: sampling
description: >-
  F and P of the four systems against the controller's sample period T (0.5-20 ms), for the
  discretization methods zoh, foh, tustin, euler and backward_diff, with the input applied at once or
  one sample late; the Table II friction curve, 0.5 and 1.5 Hz. Unstable loops are recorded, not fatal.
plant:
  friction: {model: stribeck, Fc: 0.0, Fs: 0.584, vs: 0.162, delta: 4.2, sigma: 0.62, sign: sat, dv: 0.0108}
controller:
  sample_period: [0.0005, 0.001, 0.002, 0.005, 0.01, 0.02]
  method: [zoh, foh, tustin, euler, backward_diff]
  delay: [0, 1]
reference: {freqs: [0.5, 1.5]}
simulation: {step: 0.0005, on_unstable: skip}
