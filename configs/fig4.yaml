# yaml-language-server: $schema=../nestedctl.schema.json
# Fig. 4: the standard tracking system on the linear plant (viscous friction only), 0.5 Hz.
# y and yr are indistinguishable; the plant input is a sinusoid of about 0.4 V.
name: fig4
description: standard system, linear plant, 0.5 Hz (paper's Fig. 4)
plant:
  friction: {model: viscous}
reference: {freqs: [0.5]}
systems: [standard]
