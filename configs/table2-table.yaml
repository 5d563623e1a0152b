# yaml-language-server: $schema=../nestedctl.schema.json
# The Table II curve of configs/table2.yaml (Stribeck with a saturated-linear crossing,
# dv = 1.08 cm/s) sampled on a 23-point velocity grid and simulated as a `table` curve
# (linear interpolation). Swept as it is, it reproduces Table II within the same bounds as
# configs/table2.yaml (every F within 0.63 points, the nested F within 0.04 up to 1.5 Hz,
# every P within 0.37 mm). It is also the start of the table fit in docs/studies/friction-curve.md:
#
#   nestedctl fit-friction configs/table2-table.yaml --against table2 --params F
#
# The grid is symmetric and the forces odd, so the fit keeps the curve odd and fits the 11
# forces at v > 0. It lowers the fit cost from 5.15 to 3.23, but the fitted forces zigzag
# (0.79 N at 2 cm/s between 0.48 and 0.57 N) and the nested F at 1.5 Hz moves 0.19 points
# from the paper, outside the 0.15 bound: 11 free forces against 42 cells fit details a
# friction curve should not have. That is why the default stays the 6-parameter curve.
name: table2-table
description: >-
  Table II of Vaccaro (ACC 2012) with the friction curve of configs/table2.yaml given as a
  table of 23 points (v in m/s, F in N), linearly interpolated; the start of the table fit in
  docs/studies/friction-curve.md.
plant:
  alpha: 1.3
  beta: 1.3
  friction:
    model: table
    v: [-0.5, -0.3, -0.23, -0.18, -0.14, -0.1, -0.07, -0.04, -0.02, -0.0108, -0.005, 0, 0.005, 0.0108, 0.02, 0.04, 0.07, 0.1, 0.14, 0.18, 0.23, 0.3, 0.5]
    F: [-0.31, -0.186, -0.15008, -0.23474, -0.42654, -0.57387, -0.61044, -0.60716, -0.59631, -0.59069, -0.27347, 0, 0.27347, 0.59069, 0.59631, 0.60716, 0.61044, 0.57387, 0.42654, 0.23474, 0.15008, 0.186, 0.31]
design:
  ts: 1.0
  tsv: 0.25
reference:
  amplitude: 0.05
  freqs: [0.2, 0.5, 0.8, 1.0, 1.5, 2.0]
systems: [standard, nested-measured, nested-observer, nested-reduced]
simulation:
  step: 1.0e-3
outputs:
  compare: table2
