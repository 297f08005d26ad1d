description: "emod = 100 read as 100 kPa instead of 100 MPa (100 Pa itself cannot hold the column: its self-weight overlap would be ~1 m)"
material:
  emod_Pa: 1.0e+5
