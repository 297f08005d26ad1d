# Study configuration. Every key carries its unit in its name (SI unless the suffix says
# otherwise); src/soilimpact/stages/config.py converts once to SI (`*_mm` -> `*_m`).
# Sources: paper = Jianqiu et al. (2024) Front. Mater. 11:1401018; docs/study.md = the study definition (cited by section).
# The schema (workflow/schemas/config.schema.yaml) documents every key and is validated at
# start-up; unknown keys are rejected.

outdir: results                 # every output of docs/study.md §5 is written under this folder
seed: 20240626                  # packing RNG seed (replicate r uses seed + r)
replicates: 1                   # packings per study (seed, seed + r); 2 or more give the DEM spread (error bars) of Figs. 5-6, at one more packing and set of impacts each
velocities_m_s: [1, 2, 3, 4, 5] # impact velocities v0 (paper §3.2, Table 1)
share_idle_cores: true          # a local run's idle cores go to its running DEM jobs as threads (same bits; stages/cores.py)

theory:
  # Paper convention (paper §2.3): numbers used as written, v in m/s -> reproduces Table 1.
  paper_a: 0.11                 # Duncan-Chang a (Eq. 7), as printed
  paper_b: 0.17                 # Duncan-Chang b (Eq. 7), as printed
  paper_rho: 1.8                # "1.8 g/mm^3" (paper §2.3), used as the number 1.8
  # Consistent SI reading (docs/study.md §1 unit audit): a, b in 1/MPa as printed -> 1/Pa.
  si_a_per_Pa: 1.1e-7           # 0.11 MPa^-1 = 1/E_i
  si_b_per_Pa: 1.7e-7           # 0.17 MPa^-1 = 1/(sigma1-sigma3)_ult
  si_rho_kg_m3: 1800.0          # bulk density (Table 2)
  curve_v_max_m_s: 6.0          # Fig. 2 abscissa range

column:                         # soil sample (paper Table 2, docs/study.md §2)
  length_mm: 150.0              # Table 2 soil length
  radius_mm: 10.0               # Table 2 radius (mould radius)
  bulk_density_kg_m3: 1800.0    # Table 2 -> column mass 0.0848 kg
  n_balls: 5225                 # paper §3.1
  generation_porosity: 0.30     # Table 2: porosity of each freshly generated layer (PFC distribute)
  relaxed_porosity_guess: 0.40  # sizes radii so 5225 relaxed balls fill the mould (docs/study.md §2: near 0.38; 0.40 measured at the platen pressure)
  radius_ratio: 1.3             # r_max / r_min, radii uniform in [r_min, 1.3 r_min] (docs/study.md §2)
  n_layers: 5                   # paper §3.1 five layers
  undercompaction_first: 0.10   # U_1 of Ladd (1978): first layer under-compacted by 10 %
  undercompaction_last: 0.0     # U_N
  platen_speed_m_s: 0.05        # platen compacting each layer to its target height (not in the paper)
  platen_max_pressure_Pa: 20000.0 # platen stops short of the target at this pressure
  source: generate              # generate | file (import a packing `x y z r` in metres)
  source_file: ""               # path of the imported packing when source = file

material:                       # contact model, paper Table 3 in PFC3D semantics (docs/study.md §2)
  # (write exponents with a sign: YAML 1.1, as read by PyYAML and Snakemake, takes 1.0e8 for text)
  emod_Pa: 1.0e+8               # Table 3 emod = 100, read as 100 MPa (effective modulus E*)
  kratio: 0.01                  # Table 3 kratio
  kratio_definition: kn_over_ks # PFC: kratio = kn/ks, so ks = 100 kn; alternative ks_over_kn
  fric: 0.02                    # Table 3 fric (ball-ball, ball-pebble)
  wall_fric: 0.0                # mould / floor friction (paper silent; frictionless mould)
  dp_nratio: 0.2                # Table 3 dpn, normal critical damping ratio
  dp_sratio: 0.01               # Table 3 dps, shear critical damping ratio
  dp_mode: 0                    # PFC dp_mode 0: full dashpots, always active
  cb_tenf_N: 0.01               # Table 3 cbtenf, bond tensile strength (force)
  cb_shearf_N: 0.0              # Table 3 cbshearf, bond shear strength (force)
  cb_shearf_zero_means: no_strength # PFC: 0 = any shear breaks the bond; alternative no_limit
  bond_gap_mm: 0.0              # bonds installed at contacts with gap <= this (PFC default 0)
  # rr_fric: 0.0                # rolling resistance (PFC rrlinear): |M_r| <= rr_fric Rbar Fn; absent = 0 = off

dem:                            # numerical controls (not in the paper)
  timestep_safety: 0.8          # dt = safety * min_i sqrt(m_i / k_i) (PFC-like automatic step)
  steps_per_contact: 20         # and dt <= t_c / this, t_c the shortest damped normal contact duration
  verlet_skin_mm: 0.2           # neighbour list skin; rebuilt when a ball moved > skin/2
  checkpoint_interval_steps: 200000 # HDF5 checkpoint of long runs
  progress_interval_s: 10.0     # progress line (step, time, rate, ETA) in the rule log
  max_overlap_fraction: 0.5     # blow-up guard: overlap > this * smaller radius aborts

settling:                       # protocol step 2 (docs/study.md §3)
  gravity_m_s2: 9.81
  local_damping: 0.7            # local (non-viscous) damping, quasi-static stages only
  aratio_target: 1.0e-5         # PFC solve aratio (dimensionless)
  max_steps: 3000000            # stop with an error if not reached
  rest_steps: 50000             # step 3: rest after bonding and mould removal (gravity off), at most
  rest_velocity_m_s: 5.0e-5       # step 3: the rest ends once no ball is faster than this
  density_scaling:              # per stage: none | rotational (spins slowed, weights physical: docs/density_scaling.md)
    {layers: none, pre_settling: none, settling: rotational, rest: rotational} # rotational: same column within the seed spread, 0.81x the settling cycles at paper scale

impact:                         # protocol step 4 (docs/study.md §3)
  impactor_shape: clump         # clump (paper) | flat (exact rigid disc face)
  impactor_radius_mm: 40.0      # Table 2 rigid plane radius
  impactor_thickness_mm: 20.0   # Table 2 rigid plane length
  impactor_mass_kg: 0.085       # Table 2
  impactor_n_pebbles: 4319      # paper §3.1 (target; the lattice nearest to it is used)
  drop_gap_mm: 50.0             # paper §3.2: 5 cm above the column top
  free_flight_skip: true        # advance the free flight analytically to 1 mm above contact
  rebuild_clearance_mm: 1.0     # a grain in flight rebuilds the neighbour list after half its clearance (up to this), not half the skin
  max_time_s: auto              # safety cap after first contact: auto = 20 L0/v0 + 50 transit times; a number = explicit cap (truncated run)
  rest_velocity_m_s: 0.005      # main cluster "at rest": its fastest free ball slower than this
  post_zero_transit_times: 20.0 # after zero velocity: at most max(this x elastic transit time, ...
  post_zero_loading_fraction: 0.1 # ... this x loading time) unless separated and at rest first
  slow_speed_fraction: 0.05     # also record when the impactor first falls below this x v0
  frame_interval_s: auto        # frames for ParaView / animation; auto = min_frames..2 min_frames evenly spaced
  min_frames: 50

calibration:                    # issue 8: Duncan-Chang a, b measured on the DEM column (not in the paper)
  sigma3_Pa: [0, 5000, 20000]   # confining stresses of the virtual compression tests (0 = unconfined)
  theory_sigma3_Pa: 0           # the test whose a, b give the calibrated theory curve (0: unconfined, as under impact; without a fit there, the nearest sigma3 with one stands in)
  platen_speed_m_s: 0.05        # strain control: platen speed (quasi-static check below)
  rate_check_speed_factor: 2.0  # the theory's test is repeated at this multiple of the platen speed
  rate_check_tolerance: 0.1     # ... and counts as quasi-static when q_peak, a, b change by at most this fraction
  max_axial_strain: 0.05        # end of each test (the deviator levels off by ~2 % in these columns)
  fit_strain_min: 0.005         # points with eps above this enter the fit (seating excluded)
  local_damping: 0.7            # as in PFC's lab tests (quasi-static stage)
  density_scaling: none         # none | rotational | full: 1.6x fewer cycles, q_peak within 2 %, but a, the fit's near-zero intercept, moves beyond 10 % (across zero under rotational) at paper scale: docs/density_scaling.md
  servo_gain: 0.5               # PFC servo alpha of the confining wall
  servo_interval_steps: 20      # cycles between servo updates (and stop checks)
  record_interval_steps: 200    # cycles between points of the stress-strain curve
  max_consolidation_steps: 2000000 # lateral stress brought to sigma3 within this many cycles

sensitivity:                    # issue 8: `snakemake sensitivity`; each overlay is config/overlays/<name>.yaml
  overlays: [kratio_ks_over_kn, emod_100kPa, impactor_flat, shearf_no_limit, bonds_x10, bonds_x100, bonds_x1000, bonds_x1000_no_strength, dp_mode_2]

inverse:                        # issue 8: `snakemake inverse`: which bond strength / friction comes closest to Table 1
  cb_tenf_N: [0.01, 0.1, 1.0, 10.0, 100.0] # bond tensile strengths of the sweep
  fric: [0.02, 0.3]             # ball-ball friction coefficients of the sweep
  cb_shearf_zero_means: no_limit # reading of cb_shearf_N = 0 in the sweep (no_strength breaks every bond at the first shear)

calibrate_material:             # issue 30: `snakemake --cores all calibrate_material`: which micro-parameters make eps1(v0), d0/d(v0) follow Table 1 (docs/study.md §6)
  base_configfile: config/ci.yaml # the evaluations vary this configuration (the reduced column, by default); "" = this one
  budget_evaluations: 48        # evaluations in all, budget / batch_size rounds (~1 h on 2 cores on the reduced column)
  batch_size: 4                 # proposals per round, run side by side (a packing and one job per velocity each)
  seed: 1                       # the optimizer's seed (optuna TPE; round k uses seed * 1000 + k)
  n_startup_trials: 8           # random proposals before TPE models the misfit
  penalty_misfit: 1.0           # misfit told for an evaluation without the zero-velocity measures (the inverse sweep's defined misfits: <= 0.53)
  cap_factor: 4.0               # an impactor still moving at the automatic cap continues to this many times it (then truncated: the penalty)
  landscape_axes: importance    # landscape axes: importance (optuna fANOVA on the history) | screening (Morris mu*: runs screen_material first)
  box:                          # key, range (its unit), log scale; relative_to: the range is of key / that key ("" = of the value)
    - {key: material.cb_tenf_N, low: 0.1, high: 100.0, log: true, relative_to: ""}
    - {key: material.cb_shearf_N, low: 0.1, high: 10.0, log: true, relative_to: material.cb_tenf_N}
    - {key: material.fric, low: 0.02, high: 0.6, log: false, relative_to: ""}
    - {key: material.emod_Pa, low: 3.0e+7, high: 3.0e+8, log: true, relative_to: ""}
    - {key: material.rr_fric, low: 0.0, high: 0.3, log: false, relative_to: ""} # rolling resistance (PFC rrlinear)
  screening:                    # `snakemake --cores all screen_material`: Morris elementary effects (SALib) over the same box
    trajectories: 4             # Morris trajectories r: r (k + 1) evaluations for k parameters
    levels: 4                   # grid levels per parameter
    velocities_m_s: [1, 5]      # eps1 and d0/d screened at these impact velocities
    seed: 1                     # seed of the Morris design
  confirm_replicates: 2         # `snakemake confirm_material`: the best point on this configuration, packing seeds seed, seed + 1, ...
