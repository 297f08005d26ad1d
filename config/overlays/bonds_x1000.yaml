description: "bond tensile strength x1000 (cb_tenf = 10 N), on the no-shear-limit reading (with no shear strength every bond breaks at the first shear force whatever cb_tenf)"
material:
  cb_tenf_N: 10.0
  cb_shearf_zero_means: no_limit
