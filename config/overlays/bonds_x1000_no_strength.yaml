description: "bond tensile strength x1000 (cb_tenf = 10 N) on the default no-shear-strength reading: checks that cb_tenf alone changes nothing there"
material:
  cb_tenf_N: 10.0
