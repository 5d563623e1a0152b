# yaml-language-server: $schema=../nestedctl.schema.json
# The Table II comparison with dynamic LuGre friction (Canudas de Wit et al. 1995, the paper's
# ref. [6]) that the design never saw. Its steady-state curve is the Table II Stribeck curve
# (Fs, vs, delta, sigma2 as in configs/table2.yaml) with a small Coulomb level Fc = 0.05 N
# (LuGre's g(v) must stay > 0); the bristle stiffness sigma0 = 1e4 N/m and damping
# sigma1 = 100 N s/m (critically damped to within a factor 2) add presliding dynamics.
# The model is stiff (relaxation rate sigma0 |v| / g up to ~2e5 1/s): step 1e-5 s, so that plain RK4
# integrates the bristles (at 1 ms the exponential scheme of docs/numerics.md gives F within 0.003 point;
# the committed results keep 1e-5 s).
name: lugre
description: >-
  Standard and nested systems against dynamic LuGre friction (not a friction curve); the
  controllers are the paper's, designed without any friction model.
plant:
  friction:
    model: lugre
    sigma0: 1.0e4
    sigma1: 100.0
    sigma2: 1.31
    Fc: 0.05
    Fs: 0.573
    vs: 0.147
    delta: 3.14
simulation:
  step: 1.0e-5
outputs:
  compare: table2
