description: "bond tensile strength x100 (cb_tenf = 1 N), on the no-shear-limit reading (with no shear strength every bond breaks at the first shear force whatever cb_tenf)"
material:
  cb_tenf_N: 1.0
  cb_shearf_zero_means: no_limit
