# yaml-language-server: $schema=../nestedctl.schema.json
# The paper's Table II: standard vs the three nested variants with nonlinear friction, 0.2-2 Hz.
#
# The friction curve. The paper gives its Fig. 3 curve only as a picture ("spanning about +-1 N
# over +-0.5 m/s"; "it is not important that the curve is the right model of friction"), so the
# numbers below were FITTED to the paper's Table II itself:
#
#   nestedctl fit-friction configs/table2.yaml --against table2 --params Fc,Fs,vs,sigma,delta
#
# started from Fc 0.3, Fs 0.5, vs 0.05, sigma 1.3, delta 2 (and, separately, from another
# fitted curve): both least-squares runs end at Fc ~ 1e-7, Fs 0.5732, vs 0.1466,
# sigma 1.308, delta 3.140, rounded here to 3 significant figures (Fc to 0). The fit weights
# each F by its shortfall from 100 % and each P by 0.2 mm, and leaves out the two cells where
# the paper's F is below 50 % (the standard system at 1.5 and 2 Hz). The sign is the smooth
# tanh(v / v_eps) with v_eps = 1e-3 m/s (not fitted). These are the Stribeck model's defaults.
name: table2
description: >-
  Reproduction of Table II of Vaccaro (ACC 2012): figure of merit F (%) and peak error P (mm)
  of the standard and nested tracking systems, reference 0.05 sin(2 pi f t), with nonlinear
  friction. The paper's Fig. 3 curve is only a picture: the Stribeck curve used here was
  fitted to this very table (configs/table2.yaml says how), so close agreement shows that one
  plausible curve reproduces the table, not the paper's curve itself.
plant:
  alpha: 1.3
  beta: 1.3
  friction:
    model: stribeck
    Fc: 0.0        # Coulomb level (N): the fit drives it to zero
    Fs: 0.573      # static (breakaway) level (N)
    vs: 0.147      # Stribeck velocity (m/s)
    delta: 3.14    # Stribeck exponent
    sigma: 1.31    # viscous coefficient (N s/m); the fit lands on the plant's alpha = 1.3
    sign: tanh
    v_eps: 1.0e-3  # velocity scale of the smooth sign (m/s)
design:
  ts: 1.0
  tsv: 0.25        # Ts / 4; Tso = Tsv / 3
reference:
  amplitude: 0.05
  freqs: [0.2, 0.5, 0.8, 1.0, 1.5, 2.0]
systems: [standard, nested-measured, nested-observer, nested-reduced]
simulation:
  step: 1.0e-3     # fixed RK4 step (s); halving it changes no F by more than 2e-5
outputs:
  compare: table2
