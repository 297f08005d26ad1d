description: "bond tensile strength x10 (cb_tenf = 0.1 N), on the no-shear-limit reading (with no shear strength every bond breaks at the first shear force whatever cb_tenf)"
material:
  cb_tenf_N: 0.1
  cb_shearf_zero_means: no_limit
