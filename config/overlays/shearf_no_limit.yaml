description: "cb_shearf = 0 read as no shear limit (bonds break in tension only) instead of no shear strength"
material:
  cb_shearf_zero_means: no_limit
