# yaml-language-server: $schema=../nestedctl.schema.json
# Table III, the paper's hardware table: the belt-driven cart under a digital controller. The paper
# gives none of the rig's figures; each value below is assumed or fitted, never read off the paper:
# - assumed (typical of a lab cart): controller.sample_period 1 ms, the encoder 20 um a count, the
#   velocity as the backward difference of the encoder, the amplifier's 6 V limit, equal masses on the
#   belt with the position measured on the cart; F and P scored from the encoder (outputs.score:
#   measured), as the rig's own log would score them;
# - the controllers are designed for the paper's model alpha = beta = 1.3 (model:), the plant is not;
# - fitted to Table III and to the input that the paper's Figs. 10 and 11 draw (within 0.5 V and 1 V at
#   0.5 Hz): the plant's input gain, the actuator's lag, the friction curve and the belt. A global
#   search from the earlier local fit's values (beta 1.3, lag 2 ms, Fc 0.012, Fs 0.520, vs 0.287,
#   delta 2.36, sigma 0.208, dv 0.0209, belt 29.4 Hz, zeta 0.109):
#     nestedctl fit configs/table3.yaml --method global --seed 2 --max-evals 100 \
#       --params plant.beta,actuator.lag,plant.friction.Fc,plant.friction.Fs,plant.friction.vs,\
#         plant.friction.delta,plant.friction.sigma,plant.friction.dv,plant.belt.f_res,plant.belt.zeta \
#       --bounds plant.beta=1:12,actuator.lag=0.0005:0.05,plant.friction.Fc=0.001:2,plant.friction.Fs=0.01:4,\
#         plant.friction.vs=0.01:1,plant.friction.delta=1:8,plant.friction.sigma=0.01:12,\
#         plant.friction.dv=0.0005:0.2,plant.belt.f_res=15:80,plant.belt.zeta=0.02:0.6 \
#       --input-limit standard@0.5=0.5,nested-reduced@0.5=1
#   then the same command with --f-max 3 and without --method, --seed, --max-evals (a local fit, the
#   standard system's cells judged to their 3-point aim), rounded to 3 significant figures. The values
#   below came from that search while the fit scored the cells from the true position (it dropped
#   outputs.score; fixed); the same search scored from the encoder ends nearby (beta 8.80, lag 10.7 ms,
#   belt 47.7 Hz; cost 6.08 against these values' 5.80 at --f-max 3), and the local fit from the values
#   below returns them within 0.5 % (cost 5.80 -> 5.77, 3 s).
# What it reaches, what it misses and what else was tried: docs/rig.md ("Table III").
name: table3
description: >-
  Reproduction of Table III of Vaccaro (ACC 2012), the hardware: a belt-driven cart (52.8 Hz belt,
  position measured on the cart, 11.3 ms actuator lag) under a digital controller (T = 1 ms, 20 um
  encoder, differenced velocity, 6 V limit) designed for alpha = beta = 1.3; the plant's input gain
  (8.45), friction curve, lag and belt fitted to this very table and to the input of Figs. 10 and 11.
  It misses three cells: the nested F at 1.5-2 Hz is up to 1.1 points above the rig's (listed
  below). Tried and left behind (docs/rig.md): the local fit at beta 1.3; a global fit without the
  lag, the belt or the input limits (beta 0.80 and twice the input); LuGre bristles; friction on the
  motor side; the encoder on the motor side; a filtered velocity; a one-sample delay.
plant:
  beta: 8.45
  friction: {model: stribeck, Fc: 0.00102, Fs: 2.25, vs: 0.111, delta: 7.88, sigma: 0.0384, sign: sat, dv: 0.00191}
  belt: {f_res: 52.8, zeta: 0.0585, mass_ratio: 1.0, measure: cart}
model: {alpha: 1.3, beta: 1.3}
controller: {sample_period: 0.001}
actuator: {u_max: 6.0, lag: 0.0113}
sensors: {position_resolution: 2.0e-5, velocity: difference}
outputs: {compare: table3, score: measured, aims: {F: 0.5, F_standard: 3, P_mm: 0.4}}
