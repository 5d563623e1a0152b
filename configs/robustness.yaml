# yaml-language-server: $schema=../nestedctl.schema.json
# Monte Carlo robustness: "the design requires only an approximate linear model of the plant"
# (Sec. V). The controllers are designed for the nominal model alpha = beta = 1.3; each of the
# 1,000 samples draws a different plant (alpha and beta +-30 %) and friction curve (static
# level Fs +-50 %; Fc is 0 in the Table II curve) around the Table II curve.
name: robustness
description: >-
  1,000 random plants around the nominal one (alpha, beta uniform +-30 %, friction level Fs
  uniform +-50 %), all controlled by the nominal designs (model alpha = beta = 1.3).
samples: 1000
seed: 2012
plant:
  alpha: {distribution: uniform, low: 0.91, high: 1.69}
  beta: {distribution: uniform, low: 0.91, high: 1.69}
  friction:
    model: stribeck
    Fs: {distribution: uniform, low: 0.2865, high: 0.8595}
model:
  alpha: 1.3
  beta: 1.3
reference:
  freqs: [0.2, 0.5, 1.0, 1.5, 2.0]
