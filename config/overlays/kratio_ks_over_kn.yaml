description: "kratio read as ks/kn (ks = 0.01 kn) instead of PFC's kn/ks (ks = 100 kn)"
material:
  kratio_definition: ks_over_kn
