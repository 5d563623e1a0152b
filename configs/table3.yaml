# yaml-language-server: $schema=../nestedctl.schema.json
# Table III, the paper's hardware table: the belt-driven cart under a digital controller. The paper
# gives none of the rig's figures; each value below is assumed or fitted, never read off the paper:
# - controller.sample_period 1 ms, the encoder 20 um a count, the velocity as the backward difference
#   of the encoder, the amplifier's 6 V limit: assumed (typical of a lab cart; the paper's Figs. 10-11
#   show inputs well below 6 V, so the limit does not act);
# - the belt: equal masses, position measured on the cart, resonance and damping fitted (29.4 Hz,
#   0.109), starting from configs/belt-resonance.yaml's 30 Hz that puts the stability boundary at
#   Tsv = 0.25 s where the paper met it;
# - the friction curve (Stribeck with a saturated-linear crossing): fitted to Table III with
#     nestedctl fit configs/table3.yaml --params plant.friction.Fs,plant.friction.vs,plant.friction.sigma,\
#       plant.friction.dv,plant.friction.delta,plant.belt.f_res,plant.belt.zeta,plant.friction.Fc \
#       --bounds plant.friction.delta=1:8,plant.belt.f_res=25:150,plant.belt.zeta=0.01:0.5,plant.friction.Fc=0:0.5
#   (cost 74.0 -> 66.2 from the Table II curve's values), rounded to 3 significant figures.
# The fit does not reach Table III everywhere: see docs/rig.md ("Table III") for what it reaches.
name: table3
description: >-
  Reproduction of Table III of Vaccaro (ACC 2012), the hardware: the belt-driven cart (a two-mass
  belt drive, 29.4 Hz, position measured on the cart) under a digital controller (T = 1 ms, 20 um
  encoder, differenced velocity, 6 V limit); friction and belt fitted to this very table.
plant:
  friction: {model: stribeck, Fc: 0.012, Fs: 0.520, vs: 0.287, delta: 2.36, sigma: 0.208, sign: sat, dv: 0.0209}
  belt: {f_res: 29.4, zeta: 0.109, mass_ratio: 1.0, measure: cart}
controller: {sample_period: 0.001}
actuator: {u_max: 6.0}
sensors: {position_resolution: 2.0e-5, velocity: difference}
outputs: {compare: table3}
