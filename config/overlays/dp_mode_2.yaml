# Why: with ks = 100 kn (kratio = kn/ks = 0.01) the shear dashpot, cs = 2 dp_sratio
# sqrt(m ks) = 0.5 cn, acts on top of the friction-capped shear force in dp_mode 0: at a
# contact of two 1 mm balls sliding at 1 m/s with an overlap of 1 % of a radius it is
# about 6 times fric fn = 0.02 fn, so the dashpot, not the friction, resists sliding.
# PFC's dp_mode 2 drops the shear dashpot while a contact slides, leaving friction 0.02.
description: "dp_mode 2 (PFC): no shear dashpot while a contact slides, instead of full dashpots always (dp_mode 0)"
material:
  dp_mode: 2
