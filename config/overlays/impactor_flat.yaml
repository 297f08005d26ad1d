description: "impactor as an exact rigid flat disc face instead of a clump of pebbles"
impact:
  impactor_shape: flat
