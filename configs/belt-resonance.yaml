# yaml-language-server: $schema=../nestedctl.schema.json
# The Tsv trade-off again (configs/tsv-tradeoff.yaml), now on a belt-driven cart: a two-mass belt drive
# (motor side and cart of equal mass, belt damping ratio 0.1, position measured on the cart) under a
# digital controller (T = 1 ms, velocity from the backward difference of the measured position). The
# design is still the rigid one. belt_modes.csv gives the least damped mode of each linearized loop:
# with the belt between the motor and the sensor, a faster inner loop takes damping from the belt's
# mode until the loop goes unstable. The resonance frequencies are assumptions (the paper gives none):
# with 30 Hz the boundary lands where the paper found it on its rig, Tsv = 0.25 s.
name: belt-resonance
description: >-
  Usable bandwidth (F >= 95 %) and the least damped closed-loop mode of the nested variants against
  the inner-loop settling time Tsv, on a belt drive with a 20, 30 or 40 Hz resonance (zeta 0.1, equal
  masses, position measured on the cart), digital controller T = 1 ms with a differenced velocity; the
  Table II curve. Unstable loops are recorded (F empty), not fatal.
plant:
  friction: {model: stribeck, Fc: 0.0, Fs: 0.584, vs: 0.162, delta: 4.2, sigma: 0.62, sign: sat, dv: 0.0108}
  belt: {f_res: [20, 30, 40], zeta: 0.1, mass_ratio: 1.0, measure: cart}
design:
  tsv: [0.1, 0.15, 0.2, 0.25, 0.3, 0.4, 0.5]
controller: {sample_period: 0.001}
sensors: {velocity: difference}
systems: [nested-measured, nested-observer, nested-reduced]
reference:
  freqs: [0.2, 0.5, 0.8, 1.0, 1.25, 1.5, 1.75, 2.0, 2.5, 3.0]
simulation: {on_unstable: skip}
