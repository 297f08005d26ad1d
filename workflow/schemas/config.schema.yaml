# JSON schema (Draft 2020-12) of config/config.yaml, written in YAML.
#
# Checked at start-up by the Snakefile (snakemake.utils.validate) and by
# soilimpact.stages.config.load_config. Every key is required and no unknown key is accepted, at
# every level: a misspelt key must fail loudly, not fall back to a silent default.
# (Both validators would fill a `default` of an optional key; there are none today.)
# Each description gives the unit and where the value comes from: "paper" is Jianqiu et
# al. (2024) Front. Mater. 11:1401018, "docs/study.md" is the study definition in this repository.
# Checks that JSON schema cannot express (ball size against the mould, unique velocities,
# an existing source file, ...) are in soilimpact.stages.config.check_consistency.

$schema: "https://json-schema.org/draft/2020-12/schema"
title: soilimpact study configuration
type: object
additionalProperties: false
required: [outdir, seed, replicates, velocities_m_s, share_idle_cores, theory, column, material, dem, settling, impact,
           calibration, sensitivity, inverse, calibrate_material]

$defs:
  positive_number: {type: number, exclusiveMinimum: 0}
  nonnegative_number: {type: number, minimum: 0}
  porosity: {type: number, exclusiveMinimum: 0, exclusiveMaximum: 1}
  positive_integer: {type: integer, minimum: 1}
  packing_scaling: {enum: [none, rotational]}

properties:
  outdir:
    description: Folder (relative to the working directory) under which every output of docs/study.md §5 is written.
    type: string
    minLength: 1
  seed:
    description: Packing random seed, a non-negative integer; replicate r uses seed + r.
    type: integer
    minimum: 0
  replicates:
    description: Number of independent packings of the study (ensembles), integer >= 1.
    $ref: "#/$defs/positive_integer"
  share_idle_cores:
    description: "true: in a local run (one machine), the cores that no running job holds go to the running DEM jobs as extra threads (soilimpact.stages.cores), so that the study's last long job does not run on one core beside an idle one. The engine's results do not depend on the thread count, so this changes no result; false: each job keeps its rule's threads."
    type: boolean
  velocities_m_s:
    description: Impact velocities v0 in m/s, each > 0 and distinct (paper §3.2 and Table 1 use 1, 2, 3, 4, 5).
    type: array
    minItems: 1
    items:
      $ref: "#/$defs/positive_number"

  theory:
    description: Parameters of the closed forms Eq. 12 and Eq. 17 (paper §2), in both conventions (docs/study.md §1).
    type: object
    additionalProperties: false
    required: [paper_a, paper_b, paper_rho, si_a_per_Pa, si_b_per_Pa, si_rho_kg_m3, curve_v_max_m_s]
    properties:
      paper_a:
        description: Duncan-Chang a of Eq. 7 as printed in paper §2.3 (0.11), used as a bare number (paper convention); > 0.
        $ref: "#/$defs/positive_number"
      paper_b:
        description: Duncan-Chang b of Eq. 7 as printed in paper §2.3 (0.17), used as a bare number (paper convention); >= 0 (0 is the linear limit).
        $ref: "#/$defs/nonnegative_number"
      paper_rho:
        description: Density as printed in paper §2.3 ("1.8 g/mm^3"), used as the bare number 1.8 (paper convention); > 0.
        $ref: "#/$defs/positive_number"
      si_a_per_Pa:
        description: Duncan-Chang a = 1/E_i in 1/Pa (0.11 MPa^-1 = 1.1e-7 Pa^-1), consistent SI reading of Eq. 7 (docs/study.md §1); > 0.
        $ref: "#/$defs/positive_number"
      si_b_per_Pa:
        description: Duncan-Chang b = 1/(sigma1-sigma3)_ult in 1/Pa (0.17 MPa^-1 = 1.7e-7 Pa^-1), consistent SI reading (docs/study.md §1); >= 0.
        $ref: "#/$defs/nonnegative_number"
      si_rho_kg_m3:
        description: Bulk density in kg/m^3 for the SI reading of Eqs. 12 and 17 (paper Table 2, 1800); > 0.
        $ref: "#/$defs/positive_number"
      curve_v_max_m_s:
        description: Upper end of the v0 axis of Fig. 2 in m/s (paper Fig. 2); must reach the largest velocity.
        $ref: "#/$defs/positive_number"

  column:
    description: The soil sample (paper Table 2, §3.1; docs/study.md §2).
    type: object
    additionalProperties: false
    required: [length_mm, radius_mm, bulk_density_kg_m3, n_balls, generation_porosity,
               relaxed_porosity_guess, radius_ratio, n_layers, undercompaction_first,
               undercompaction_last, platen_speed_m_s, platen_max_pressure_Pa, source,
               source_file]
    properties:
      length_mm:
        description: Soil column length in mm (paper Table 2, 150); > 0.
        $ref: "#/$defs/positive_number"
      radius_mm:
        description: Column (mould) radius in mm (paper Table 2, 10); > 0 and wider than the largest ball.
        $ref: "#/$defs/positive_number"
      bulk_density_kg_m3:
        description: Bulk density of the column in kg/m^3 (paper Table 2, 1800); fixes the column mass.
        $ref: "#/$defs/positive_number"
      n_balls:
        description: Number of balls of the column, integer (paper §3.1, 5225).
        $ref: "#/$defs/positive_integer"
      generation_porosity:
        description: Porosity of each freshly generated, still overlapping layer, dimensionless in (0, 1) (paper Table 2, 0.30; PFC `ball distribute porosity`).
        $ref: "#/$defs/porosity"
      relaxed_porosity_guess:
        description: Porosity assumed for the relaxed packing when sizing the radii so the balls fill the mould, dimensionless in (0, 1) (docs/study.md §2, 0.38).
        $ref: "#/$defs/porosity"
      radius_ratio:
        description: r_max / r_min, radii uniform in [r_min, radius_ratio * r_min], dimensionless >= 1 (docs/study.md §2, 1.3).
        type: number
        minimum: 1
      n_layers:
        description: Number of layers of the under-compaction packing, integer (paper §3.1, 5).
        $ref: "#/$defs/positive_integer"
      undercompaction_first:
        description: Under-compaction U_1 of the first (bottom) layer, fraction in [0, 1) (Ladd 1978; docs/study.md §3).
        type: number
        minimum: 0
        exclusiveMaximum: 1
      undercompaction_last:
        description: Under-compaction U_N of the last (top) layer, fraction in [0, 1) (Ladd 1978; docs/study.md §3).
        type: number
        minimum: 0
        exclusiveMaximum: 1
      platen_speed_m_s:
        description: Speed of the top platen that compacts each layer to its under-compaction target height, m/s (not in the paper); > 0.
        $ref: "#/$defs/positive_number"
      platen_max_pressure_Pa:
        description: The platen stops short of its target when the layer pushes back with this mean pressure, Pa (not in the paper); > 0.
        $ref: "#/$defs/positive_number"
      source:
        description: Where the packing comes from, "generate" (layered under-compaction, docs/study.md §3) or "file" (import `x y z r` in metres).
        enum: [generate, file]
      source_file:
        description: Path of the packing to import when source is "file" (must exist then); ignored, usually "", otherwise.
        type: string

  material:
    description: Contact model, paper Table 3 read in PFC3D semantics (linear contact bond with dashpots; docs/study.md §2).
    type: object
    additionalProperties: false
    required: [emod_Pa, kratio, kratio_definition, fric, wall_fric, dp_nratio, dp_sratio,
               dp_mode, cb_tenf_N, cb_shearf_N, cb_shearf_zero_means, bond_gap_mm]
    properties:
      emod_Pa:
        description: Effective modulus E* in Pa of the deformability method kn = A E*/L (paper Table 3 emod = 100, read as 100 MPa = 1.0e+8 Pa).
        $ref: "#/$defs/positive_number"
      kratio:
        description: Normal-to-shear stiffness ratio, dimensionless > 0 (paper Table 3, 0.01); see kratio_definition.
        $ref: "#/$defs/positive_number"
      kratio_definition:
        description: How kratio is read, "kn_over_ks" (PFC, so ks = kn/kratio) or "ks_over_kn" (docs/study.md §2).
        enum: [kn_over_ks, ks_over_kn]
      fric:
        description: Friction coefficient ball-ball and ball-pebble, dimensionless >= 0 (paper Table 3, 0.02).
        $ref: "#/$defs/nonnegative_number"
      wall_fric:
        description: Friction coefficient ball-mould and ball-floor, dimensionless >= 0 (paper silent; 0 = frictionless mould).
        $ref: "#/$defs/nonnegative_number"
      dp_nratio:
        description: Normal critical damping ratio of the dashpot, dimensionless >= 0 (paper Table 3 dpn, 0.2).
        $ref: "#/$defs/nonnegative_number"
      dp_sratio:
        description: Shear critical damping ratio of the dashpot, dimensionless >= 0 (paper Table 3 dps, 0.01).
        $ref: "#/$defs/nonnegative_number"
      dp_mode:
        description: PFC dashpot mode, integer 0-3 (0 = full dashpots, always active; docs/study.md §2).
        type: integer
        enum: [0, 1, 2, 3]
      cb_tenf_N:
        description: Contact bond tensile strength in N (paper Table 3 cbtenf, 0.01); >= 0.
        $ref: "#/$defs/nonnegative_number"
      cb_shearf_N:
        description: Contact bond shear strength in N (paper Table 3 cbshearf, 0); >= 0, 0 read per cb_shearf_zero_means.
        $ref: "#/$defs/nonnegative_number"
      cb_shearf_zero_means:
        description: Reading of cb_shearf_N = 0, "no_strength" (PFC, any shear force breaks the bond) or "no_limit" (docs/study.md §2).
        enum: [no_strength, no_limit]
      bond_gap_mm:
        description: Bonds are installed at contacts whose gap is at most this, in mm (PFC default 0); >= 0.
        $ref: "#/$defs/nonnegative_number"
      rr_fric:
        description: Rolling resistance coefficient of PFC's rrlinear model, dimensionless >= 0 (rolling moment |M_r| <= rr_fric Rbar Fn, rolling stiffness ks Rbar^2, at every contact; soil DEM's stand-in for grain shape). Optional, absent = 0 = off (the paper's Table 3 has none); no default is filled in, so that the impacts' parameters, their rerun triggers and checkpoint keys stay those of a configuration without it.
        $ref: "#/$defs/nonnegative_number"

  dem:
    description: Numerical controls of the DEM engine (not in the paper).
    type: object
    additionalProperties: false
    required: [timestep_safety, steps_per_contact, verlet_skin_mm, checkpoint_interval_steps, progress_interval_s, max_overlap_fraction]
    properties:
      timestep_safety:
        description: Safety factor of the time step dt = safety * min sqrt(m/k), dimensionless in (0, 1].
        type: number
        exclusiveMinimum: 0
        maximum: 1
      steps_per_contact:
        description: The time step also resolves every contact it may integrate, dt <= t_c / this, t_c the shortest damped normal contact duration pi / (w0 sqrt(1 - beta^2)) over the neighbour-list pairs and the balls against a wall; dimensionless, >= 1.
        type: number
        minimum: 1
      verlet_skin_mm:
        description: Verlet neighbour-list skin in mm; the list is rebuilt once a ball has moved skin/2; > 0.
        $ref: "#/$defs/positive_number"
      checkpoint_interval_steps:
        description: Steps between HDF5 checkpoints of long runs, integer >= 1.
        $ref: "#/$defs/positive_integer"
      progress_interval_s:
        description: Wall-clock seconds between progress lines in the rule log; > 0.
        $ref: "#/$defs/positive_number"
      max_overlap_fraction:
        description: Blow-up guard, an overlap above this fraction of the smaller radius aborts the run; dimensionless in (0, 1].
        type: number
        exclusiveMinimum: 0
        maximum: 1

  settling:
    description: Protocol steps 2 and 3, gravity settling and release (paper §3.1; docs/study.md §3).
    type: object
    additionalProperties: false
    required: [gravity_m_s2, local_damping, aratio_target, max_steps, rest_steps, rest_velocity_m_s,
               density_scaling]
    properties:
      gravity_m_s2:
        description: Gravitational acceleration during settling in m/s^2 (9.81); > 0.
        $ref: "#/$defs/positive_number"
      local_damping:
        description: PFC local (non-viscous) damping coefficient of the quasi-static stages only, dimensionless in [0, 1) (docs/study.md §3, 0.7).
        type: number
        minimum: 0
        exclusiveMaximum: 1
      aratio_target:
        description: Target mean unbalanced-force ratio, dimensionless > 0 (PFC `solve aratio`; the paper's "1e-5 N"; docs/study.md §3).
        $ref: "#/$defs/positive_number"
      max_steps:
        description: Settling steps allowed before the run stops with an error, integer >= 1.
        $ref: "#/$defs/positive_integer"
      rest_steps:
        description: Protocol step 3, at most this many cycles of rest after bonding, mould removal and gravity off; the rest ends earlier once no ball moves faster than settling.rest_velocity_m_s.
        type: integer
        minimum: 0
      rest_velocity_m_s:
        description: Protocol step 3, the rest ends once no ball moves faster than this, m/s (not in the paper); > 0.
        $ref: "#/$defs/positive_number"
      density_scaling:
        description: Density scaling of the packing's quasi-static stages, stage by stage (layers - the layers' compaction, pre_settling, settling, rest) - "none", or "rotational" (each free ball's moment of inertia raised so that its rotational critical step equals its translational one; the masses, so gravity's pull, stay physical; dem.integrate.rotational_scaling). The column is handed over with the spheres' own inertia. docs/density_scaling.md.
        type: object
        additionalProperties: false
        required: [layers, pre_settling, settling, rest]
        properties:
          layers: {$ref: "#/$defs/packing_scaling"}
          pre_settling: {$ref: "#/$defs/packing_scaling"}
          settling: {$ref: "#/$defs/packing_scaling"}
          rest: {$ref: "#/$defs/packing_scaling"}

  impact:
    description: Protocol step 4, the impact (paper §3.2, Table 2; docs/study.md §3).
    type: object
    additionalProperties: false
    required: [impactor_shape, impactor_radius_mm, impactor_thickness_mm, impactor_mass_kg,
               impactor_n_pebbles, drop_gap_mm, free_flight_skip, rebuild_clearance_mm,
               max_time_s, rest_velocity_m_s,
               post_zero_transit_times, post_zero_loading_fraction, slow_speed_fraction,
               frame_interval_s, min_frames]
    properties:
      impactor_shape:
        description: Impactor model, "clump" of overlapping pebbles (paper §3.1) or "flat" exact rigid disc face.
        enum: [clump, flat]
      impactor_radius_mm:
        description: Impactor (rigid plane) radius in mm (paper Table 2, 40); > 0 and at least the column radius.
        $ref: "#/$defs/positive_number"
      impactor_thickness_mm:
        description: Impactor thickness in mm (paper Table 2 "length", 20); > 0.
        $ref: "#/$defs/positive_number"
      impactor_mass_kg:
        description: Impactor mass in kg (paper Table 2, 0.085); > 0.
        $ref: "#/$defs/positive_number"
      impactor_n_pebbles:
        description: Target number of pebbles of the clump impactor, integer (paper §3.1, 4319; the nearest lattice is used).
        $ref: "#/$defs/positive_integer"
      drop_gap_mm:
        description: Initial gap between impactor face and column top in mm (paper §3.2, 50); > 0.
        $ref: "#/$defs/positive_number"
      free_flight_skip:
        description: If true, the force-free flight is advanced analytically to 1 mm above contact (saves steps, same result).
        type: boolean
      rebuild_clearance_mm:
        description: >-
          A grain in flight (no neighbour within the Verlet skin) triggers a neighbour rebuild
          only once it has moved half its clearance to the nearest ball, credited up to this
          many mm, instead of half a skin: the same contacts, fewer rebuilds while the column
          splashes (soilimpact.dem.neighbours.displacement_weights). 0 = the plain skin test.
        type: number
        minimum: 0
      max_time_s:
        description: >-
          Safety cap on simulated time after first contact, s. "auto" (default) derives it from
          the physics (soilimpact.stages.impact.run.auto_max_time_s: 20 L0/v0 + 50 elastic transit times of
          the column) and a run that reaches it fails with a message saying what to raise; a
          number > 0 is an explicit cap: the run stops there and its outputs say so (truncated,
          a quick look).
        oneOf:
          - {const: auto}
          - $ref: "#/$defs/positive_number"
      rest_velocity_m_s:
        description: The main cluster counts as at rest when its fastest free ball is slower than this, in m/s; > 0.
        $ref: "#/$defs/positive_number"
      post_zero_transit_times:
        description: After the zero-velocity instant the run goes on until the impactor has separated and the main cluster is at rest, or at most for a window of the larger of this many elastic transit times of the column and post_zero_loading_fraction of the loading time; > 0.
        $ref: "#/$defs/positive_number"
      post_zero_loading_fraction:
        description: See post_zero_transit_times; the window's share of the loading time (first contact to zero velocity); >= 0.
        $ref: "#/$defs/nonnegative_number"
      slow_speed_fraction:
        description: The instant the impactor's speed first falls below this fraction of v0 is recorded beside the zero-velocity instant (time, penetration, eps1), to show what the final creep costs and changes; in (0, 1).
        type: number
        exclusiveMinimum: 0
        exclusiveMaximum: 1
      frame_interval_s:
        description: Simulated time between frames (positions, velocities, displacement of every ball) in run.h5 / run.xdmf, s; "auto" keeps between min_frames and 2 min_frames evenly spaced frames over the whole run.
        oneOf:
          - {const: auto}
          - $ref: "#/$defs/positive_number"
      min_frames:
        description: With frame_interval_s = auto, the fewest frames kept (integer >= 2).
        type: integer
        minimum: 2

  calibration:
    description: Issue 8, virtual compression tests of the settled column and the Duncan-Chang fit eps/(sigma1-sigma3) = a + b eps (soilimpact.stages.calibration; not in the paper).
    type: object
    additionalProperties: false
    required: [sigma3_Pa, theory_sigma3_Pa, platen_speed_m_s, rate_check_speed_factor, rate_check_tolerance,
               max_axial_strain, fit_strain_min, local_damping, density_scaling, servo_gain, servo_interval_steps,
               record_interval_steps, max_consolidation_steps]
    properties:
      sigma3_Pa:
        description: Confining stresses of the tests in Pa, distinct, each >= 0 (0 = unconfined compression).
        type: array
        minItems: 1
        uniqueItems: true
        items:
          $ref: "#/$defs/nonnegative_number"
      theory_sigma3_Pa:
        description: The confining stress (one of sigma3_Pa) whose fitted a, b give the calibrated theory curve, Pa; 0 = unconfined, the impact's state.
        $ref: "#/$defs/nonnegative_number"
      platen_speed_m_s:
        description: Speed of the loading platen in m/s (strain control); > 0.
        $ref: "#/$defs/positive_number"
      rate_check_speed_factor:
        description: The theory's test is repeated at this multiple of platen_speed_m_s to check it is quasi-static; > 0 and not 1.
        $ref: "#/$defs/positive_number"
      rate_check_tolerance:
        description: Largest relative change of q_peak, a and b between the two speeds for the test to count as quasi-static; > 0.
        $ref: "#/$defs/positive_number"
      max_axial_strain:
        description: Axial strain at which each test ends (dimensionless), in (0, 0.5].
        type: number
        exclusiveMinimum: 0
        maximum: 0.5
      fit_strain_min:
        description: Only points with a larger axial strain enter the fit (seating excluded); >= 0 and below max_axial_strain.
        $ref: "#/$defs/nonnegative_number"
      local_damping:
        description: PFC local damping of the balls during the tests (quasi-static, as in PFC lab tests), in [0, 1).
        type: number
        minimum: 0
        exclusiveMaximum: 1
      density_scaling:
        description: Density scaling in the tests (quasi-static, no gravity; the test's answer is checked by the rate check) - "none"; "full", PFC's (inertial masses and moments of inertia raised so that no ball's critical step is below the median ball's, dem.integrate.density_scaling); or "rotational" (moments of inertia only, each ball's rotational step its translational one, dem.integrate.rotational_scaling). docs/density_scaling.md.
        enum: [none, rotational, full]
      servo_gain:
        description: PFC servo factor alpha of the confining wall, in (0, 1].
        type: number
        exclusiveMinimum: 0
        maximum: 1
      servo_interval_steps:
        description: Cycles between servo updates and stop checks, integer >= 1.
        $ref: "#/$defs/positive_integer"
      record_interval_steps:
        description: Cycles between recorded points of the stress-strain curve, integer >= 1.
        $ref: "#/$defs/positive_integer"
      max_consolidation_steps:
        description: The confining stress must settle at sigma3 within this many cycles, else the test stops with an error; integer >= 1.
        $ref: "#/$defs/positive_integer"

  sensitivity:
    description: Issue 8, the sensitivity target (`snakemake sensitivity`) over the ambiguous readings of docs/study.md §2.
    type: object
    additionalProperties: false
    required: [overlays]
    properties:
      overlays:
        description: Names of config overlays, each the file config/overlays/<name>.yaml (keys to change, plus a description); distinct.
        type: array
        uniqueItems: true
        items:
          type: string
          pattern: "^[A-Za-z0-9_]+$"

  inverse:
    description: Issue 8, the inverse sweep (`snakemake inverse`) over bond strength and friction against Table 1.
    type: object
    additionalProperties: false
    required: [cb_tenf_N, fric, cb_shearf_zero_means]
    properties:
      cb_tenf_N:
        description: Bond tensile strengths of the sweep in N, each > 0, distinct.
        type: array
        minItems: 1
        uniqueItems: true
        items:
          $ref: "#/$defs/positive_number"
      fric:
        description: Ball-ball friction coefficients of the sweep, each >= 0, distinct.
        type: array
        minItems: 1
        uniqueItems: true
        items:
          $ref: "#/$defs/nonnegative_number"
      cb_shearf_zero_means:
        description: Reading of cb_shearf_N = 0 in the sweep (see material.cb_shearf_zero_means).
        enum: [no_strength, no_limit]

  calibrate_material:
    description: Issue 30, which DEM material reproduces Table 1 - the optimizer over the micro-parameters (`snakemake calibrate_material`), the Morris screening of the same box (`snakemake screen_material`) and the confirmation of the best point (`snakemake confirm_material`); soilimpact.stages.material_calibration, docs/study.md §6.
    type: object
    additionalProperties: false
    required: [base_configfile, budget_evaluations, batch_size, seed, n_startup_trials, penalty_misfit,
               cap_factor, landscape_axes, box, screening, confirm_replicates]
    properties:
      base_configfile:
        description: The configuration the evaluations vary (a path relative to the repository root, validated like the study's); "" = the configuration Snakemake runs with. Default the reduced column config/ci.yaml. Outputs go under the running configuration's outdir, calibrate_material/.
        type: string
      budget_evaluations:
        description: Evaluations in all, a whole number of rounds of batch_size (budget / batch_size rounds); a larger budget later continues the same optimizer.
        $ref: "#/$defs/positive_integer"
      batch_size:
        description: Proposals per round, asked of the optimizer at once and run side by side.
        $ref: "#/$defs/positive_integer"
      seed:
        description: Seed of the optimizer's sampler (optuna TPE; round k uses seed * 1000 + k); integer >= 0.
        type: integer
        minimum: 0
      n_startup_trials:
        description: Random proposals (TPE's start-up) before the sampler models the misfit; integer >= 0.
        type: integer
        minimum: 0
      penalty_misfit:
        description: The misfit (dimensionless) told to the optimizer for an evaluation whose misfit is undefined (an impactor that did not stop within the run, a blow-up); history.csv marks it `penalty`. > 0.
        $ref: "#/$defs/positive_number"
      cap_factor:
        description: An evaluation's impact whose impactor still moves at the automatic cap (impact.max_time_s = auto, which stops the study's own impacts with an error) continues from its checkpoint to this many times the cap; one still moving then ends truncated and gets penalty_misfit. >= 1 (1 - the study's error).
        type: number
        minimum: 1
      landscape_axes:
        description: How the landscape figure picks its two parameters - importance (optuna's fANOVA importance over the history) or screening (Morris mu*, which makes calibrate_material run screen_material first).
        enum: [importance, screening]
      box:
        description: The search box, at least two parameters (the landscape has two axes).
        type: array
        minItems: 2
        items:
          type: object
          additionalProperties: false
          required: [key, low, high, log, relative_to]
          properties:
            key:
              description: Dotted configuration key searched (material.cb_tenf_N), a numeric key of the sections material, column, settling, impact or dem; in its own unit.
              type: string
              pattern: "^[a-z_]+\\.[A-Za-z0-9_]+$"
            low:
              description: Lower bound, in the key's unit (or of the ratio with relative_to).
              type: number
            high:
              description: Upper bound, above low.
              type: number
            log:
              description: Search (and screen) in log10 of the value; needs low > 0.
              type: boolean
            relative_to:
              description: '"" = low, high bound the value itself; a key = they bound the ratio key / that key''s value (proposed, if in the box before this entry, else the base configuration''s).'
              type: string
              pattern: "^([a-z_]+\\.[A-Za-z0-9_]+)?$"
      screening:
        description: The Morris screening of the box (SALib), `snakemake screen_material`.
        type: object
        additionalProperties: false
        required: [trajectories, levels, velocities_m_s, seed]
        properties:
          trajectories:
            description: Morris trajectories r; the screening runs r (k + 1) evaluations for k parameters.
            $ref: "#/$defs/positive_integer"
          levels:
            description: Grid levels per parameter (even, >= 2).
            type: integer
            minimum: 2
            multipleOf: 2
          velocities_m_s:
            description: Impact velocities (m/s) at which eps1 and d0/d are screened, distinct.
            type: array
            minItems: 1
            uniqueItems: true
            items:
              $ref: "#/$defs/positive_number"
          seed:
            description: Seed of the Morris design; integer >= 0.
            type: integer
            minimum: 0
      confirm_replicates:
        description: Packing seeds (seed, seed + 1, ...) on which `snakemake confirm_material` runs the best point on the running configuration (the study's scale); integer >= 1.
        $ref: "#/$defs/positive_integer"
