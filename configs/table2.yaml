# yaml-language-server: $schema=../nestedctl.schema.json
# The paper's Table II: standard vs the three nested variants with nonlinear friction, 0.2-2 Hz.
#
# The friction curve. The paper gives its Fig. 3 curve only as a picture ("spanning about +-1 N
# over +-0.5 m/s"; "it is not important that the curve is the right model of friction"), so the
# numbers below were FITTED to the paper's Table II itself, over all 42 cells (24 F, 18 P):
#
#   nestedctl fit-friction configs/table2.yaml --against table2 --params Fs,vs,sigma,delta,dv
#
# started from the sharp curve of configs/table2-sharp.yaml with sign: sat, dv: 0.01 (the fit
# ends at Fs 0.5841, vs 0.1618, sigma 0.6203, delta 4.195, dv 0.01082; rounded here to 3
# significant figures), and again, as written above, from the rounded values (same optimum).
# Fc stays 0: fitting it too (it starts from 0.001) ends at another curve of about the same
# cost (Fc 0.35, sigma 0.42, delta 7.9), which also meets the bounds but fits a little worse.
# Each F residual is divided by min(0.01 + 0.2 (100 - F), 1) points, each P by 0.2 mm.
#
# What makes the standard system's column come right is the zero crossing: the sign is
# saturated-linear, clip(v / dv, -1, 1), so the force passes through zero on a ramp 2 dv =
# 2.2 cm/s wide (invisible on Fig. 3's +-0.5 m/s axis). dv is part of the curve here, not a
# numerical regularization. configs/table2-sharp.yaml keeps the previous curve (a sharp tanh
# crossing, v_eps = 1 mm/s) for comparison: it misses the standard system at 1.5 and 2 Hz.
name: table2
description: >-
  Reproduction of Table II of Vaccaro (ACC 2012): figure of merit F (%) and peak error P (mm)
  of the standard and nested tracking systems, reference 0.05 sin(2 pi f t), with nonlinear
  friction. The paper's Fig. 3 curve is only a picture: the Stribeck curve used here (with a
  saturated-linear zero crossing 2.2 cm/s wide) was fitted to this very table
  (configs/table2.yaml says how), so close agreement shows that one plausible curve reproduces
  the table, not the paper's curve itself.
plant:
  alpha: 1.3
  beta: 1.3
  friction:
    model: stribeck
    Fc: 0.0        # Coulomb level (N)
    Fs: 0.584      # static (breakaway) level (N)
    vs: 0.162      # Stribeck velocity (m/s)
    delta: 4.2     # Stribeck exponent
    sigma: 0.62    # viscous coefficient (N s/m)
    sign: sat      # sgn(v) -> clip(v / dv, -1, 1)
    dv: 0.0108     # half-width of the zero crossing's linear ramp (m/s), fitted
design:
  ts: 1.0
  tsv: 0.25        # Ts / 4; Tso = Tsv / 3
reference:
  amplitude: 0.05
  freqs: [0.2, 0.5, 0.8, 1.0, 1.5, 2.0]
systems: [standard, nested-measured, nested-observer, nested-reduced]
simulation:
  step: 1.0e-3     # fixed RK4 step (s); halving it changes no F or P by more than 1e-4
outputs:
  compare: table2
