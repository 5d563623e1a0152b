# yaml-language-server: $schema=../nestedctl.schema.json
# Monte Carlo robustness: "the design requires only an approximate linear model of the plant"
# (Sec. V). The controllers are designed for the nominal model alpha = beta = 1.3; each of the
# 1,000 samples draws a different plant (input gain beta +-30 %) and friction curve around the
# Table II curve: its viscous coefficient sigma +-30 % and static level Fs +-50 % (Fc is 0 in the
# Table II curve). Under the Stribeck model the plant's viscous term is plant.friction.sigma, not
# plant.alpha (plant.alpha is only the viscous coefficient of models without their own), so sigma
# is what is drawn.
name: robustness
description: >-
  1,000 random plants around the nominal one (input gain beta and viscous coefficient sigma
  uniform +-30 %, friction level Fs uniform +-50 %), all controlled by the nominal designs
  (model alpha = beta = 1.3).
samples: 1000
seed: 2012
plant:
  beta: {distribution: uniform, low: 0.91, high: 1.69}
  friction:
    model: stribeck
    sigma: {distribution: uniform, low: 0.917, high: 1.703}
    Fs: {distribution: uniform, low: 0.2865, high: 0.8595}
model:
  alpha: 1.3
  beta: 1.3
reference:
  freqs: [0.2, 0.5, 1.0, 1.5, 2.0]
