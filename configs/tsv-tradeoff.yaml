# yaml-language-server: $schema=../nestedctl.schema.json
# How the usable bandwidth grows as the inner velocity loop gets faster (Sec. IV: "Making Tsv
# smaller increases the inner-loop bandwidth"; on the hardware Tsv < 0.25 s excited a belt
# resonance, which this rigid-body plant does not model).
name: tsv-tradeoff
description: >-
  Usable bandwidth (F >= 95 %) of the nested variants against the inner-loop settling time Tsv
  (Tso = Tsv/3), with the standard system (independent of Tsv) as the baseline.
plant:
  friction: {model: stribeck}
design:
  tsv: [0.1, 0.15, 0.2, 0.25, 0.3, 0.4, 0.5]
reference:
  freqs: [0.2, 0.5, 0.8, 1.0, 1.25, 1.5, 1.75, 2.0, 2.5, 3.0, 3.5, 4.0, 5.0, 6.0]
