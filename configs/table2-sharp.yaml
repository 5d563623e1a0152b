# yaml-language-server: $schema=../nestedctl.schema.json
# The paper's Table II with the previous, sharp-crossing friction curve, kept for comparison
# (the default is configs/table2.yaml). With this curve the nested variants match within 0.09
# points up to 1.5 Hz, but the standard system falls to 27.9 % at 1.5 Hz and 5.5 % at 2 Hz
# (the paper: 37.1 and 34.8): the cart sticks at the sharp crossing. See docs/studies/friction-curve.md.
#
# The numbers below were fitted to Table II, leaving out the two cells where the paper's F is
# below 50 % (the standard system at 1.5 and 2 Hz) and with the F scale uncapped:
#
#   nestedctl fit-friction configs/table2-sharp.yaml --against table2 --params Fc,Fs,vs,sigma,delta \
#       --min-f 50 --f-max 100
#
# Run as written (Fc starts from 0.001) it ends at Fc 8e-11, Fs 0.5732, vs 0.1466, sigma 1.310,
# delta 3.139 (cost 1.504); from Fc 0.3, Fs 0.5, vs 0.05, sigma 1.3, delta 2 it ends at the same
# curve (Fc 2e-7, the rest equal to 4 figures). Rounded to 3 significant figures (Fc to 0). The sign is the smooth tanh(v / v_eps)
# with v_eps = 1e-3 m/s, a numerical regularization (not fitted; results are within about
# 0.07 points of the sharp-sign limit). These are the Stribeck model's defaults
# (nestedctl.friction.FIG3). Fitted over all 42 cells instead (no --min-f, F scale capped at
# 1 point) a sharp curve does not get the standard system right either: sigma rises to 3.4,
# F at 2 Hz reaches only 14.6 % and F at 0.5 Hz falls below 95 % (the first claim fails).
name: table2-sharp
description: >-
  Table II of Vaccaro (ACC 2012) with the previous, sharp-crossing friction curve (tanh,
  v_eps = 1 mm/s), kept for comparison: figure of merit F (%) and peak error P (mm)
  of the standard and nested tracking systems, reference 0.05 sin(2 pi f t), with nonlinear
  friction. The paper's Fig. 3 curve is only a picture: the Stribeck curve used here was
  fitted to this very table (this config's comments say how), so close agreement shows that one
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
