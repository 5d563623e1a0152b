# yaml-language-server: $schema=../nestedctl.schema.json
# Table III by a global fit (issue 23): configs/table3.yaml's rig (belt, 1 ms controller, 20 um encoder,
# differenced velocity, 6 V limit) with the design model held at the paper's alpha = beta = 1.3 and the
# real plant's input gain and friction curve found by differential evolution over
#   nestedctl fit configs/table3.yaml --method global --seed 0 --max-evals 60 \
#     --params plant.beta,plant.friction.Fc,plant.friction.Fs,plant.friction.vs,plant.friction.delta,\
#       plant.friction.sigma,plant.friction.dv \
#     --bounds plant.beta=0.5:2,plant.friction.Fc=0.001:0.5,plant.friction.Fs=0.05:2,plant.friction.vs=0.01:1,\
#       plant.friction.delta=1:8,plant.friction.sigma=0.01:2,plant.friction.dv=0.001:0.2
# (with model: {beta: 1.3} added to table3.yaml, so that plant.beta does not re-design the controllers):
# cost 66.2 -> 22.9, where the local fit from the same start stays at 66.2. Values to 3 significant figures.
# It reaches the cells far better than table3.yaml but breaks one hardware statement: at 1.5 Hz
# F(observer) 95.87 < F(measured) 96.07; and it needs an input gain of 0.80 against the design's 1.3.
# docs/rig.md ("Table III") compares the two.
name: table3-global
description: >-
  Table III by a global fit: the rig of table3.yaml, the design model at alpha = beta = 1.3, the plant's
  input gain (0.80) and a softer friction curve found by differential evolution.
plant:
  beta: 0.798
  friction: {model: stribeck, Fc: 0.0059, Fs: 0.176, vs: 0.223, delta: 6.97, sigma: 0.792, sign: sat, dv: 0.00289}
  belt: {f_res: 29.4, zeta: 0.109, mass_ratio: 1.0, measure: cart}
model: {alpha: 1.3, beta: 1.3}
controller: {sample_period: 0.001}
actuator: {u_max: 6.0}
sensors: {position_resolution: 2.0e-5, velocity: difference}
outputs: {compare: table3}
