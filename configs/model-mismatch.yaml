# yaml-language-server: $schema=../nestedctl.schema.json
# The design "requires only an approximate linear model of the plant" (Sec. V): the controllers
# are designed for alpha = beta = 1.3 while the simulated plant's input gain beta ranges 0.8-1.8.
name: model-mismatch
description: >-
  Designs for the model alpha = beta = 1.3; the simulated plant's beta from 0.8 to 1.8.
plant:
  beta: [0.8, 1.0, 1.2, 1.3, 1.4, 1.6, 1.8]
  friction: {model: stribeck}
model:
  alpha: 1.3
  beta: 1.3
