"""The metrics of one impact (docs/study.md §4) from its ImpactRun.

``impact_metrics`` measures the snapshots and time series of ``run_impact`` with the pure
functions of ``soilimpact.analysis.measure`` (definitions there, copied into every
metrics.json) and says, for each measure that is undefined, why (``<key>_note``).
"""
import numpy as np

from soilimpact.analysis import measure
from soilimpact.dem import energy as en

from .run import IMPACT_DEFAULTS


def _column_state(snap, nc):
    """Column-only arrays of a snapshot (pebbles dropped; bonds among column balls)."""
    bi, bj = snap["bond_i"], snap["bond_j"]
    keep = (bi < nc) & (bj < nc)
    return (snap["pos_m"][:nc], snap["radius_m"][:nc], snap["mass_kg"][:nc],
            (bi[keep], bj[keep]))


def _mm(x):
    return None if x is None else float(x) * 1e3


def _profile_mm(profile):
    z, d = profile
    return {"z_mm": [_mm(v) for v in z], "d_mm": [_mm(v) for v in d]}


#: what each stop_reason of metrics.json means
STOP_REASONS = {
    "rest": "after zero velocity the impactor separated and the main cluster came to rest",
    "post_zero_window": "the post-zero window ended (impactor still touching or the main "
                        "cluster still moving); the residual state is that instant's",
    "max_time": "truncated at an explicit impact.max_time_s: measures past it are null",
}


def impact_metrics(run, imp, v0_m_s, slab_m=None,
                   slow_fraction=IMPACT_DEFAULTS["slow_speed_fraction"]):
    """The metrics of docs/study.md §4 from an ImpactRun (definitions: measure.DEFINITIONS)."""
    nc = run.n_column
    s = run.series
    snaps = run.snapshots
    pos0, r0, mass0, bonds0 = _column_state(snaps["initial"], nc)
    if slab_m is None:
        slab_m = measure.SLAB_DIAMETERS * measure.mean_diameter(r0)
    gap = measure.CONTACT_GAP_DIAMETERS * measure.mean_diameter(r0)
    L0 = run.length0_m
    initial = measure.measure_state(pos0, r0, mass0, bonds0, slab_m=slab_m, floor_z=run.floor_z,
                                    contact_gap_m=gap)
    d0 = initial["end"]["d_m"]
    out = {"v0_m_s": float(v0_m_s), "impactor_shape": imp.shape, "n_pebbles": imp.n_pebbles,
           "n_balls": int(nc), "column_length_mm": _mm(L0), "slab_mm": _mm(slab_m),
           "contact_gap_mm": _mm(gap), "d0_mm": _mm(d0),
           "main_cluster_fraction_initial": initial["main_fraction"],
           "stop_reason": run.stop_reason,
           "truncated": run.stop_reason == "max_time"}
    out.update(run.limits)
    notes = {"d0_mm": initial["end"]["note"],
             "stop_reason": STOP_REASONS.get(run.stop_reason, run.stop_reason)}
    i_fc = int(np.flatnonzero(s["step"] == run.events["first_contact_step"])[0])
    height = s["impactor_bottom_z_m"] - run.floor_z

    # zero-velocity instant
    zv = snaps.get("zero_velocity")
    if zv is not None:
        i_zv = int(np.flatnonzero(s["step"] == zv["step"])[0])
        face = float(s["impactor_bottom_z_m"][i_zv])
        L = face - run.floor_z
        pos, r, mass, bonds = _column_state(zv, nc)
        st = measure.measure_state(pos, r, mass, bonds, slab_m=slab_m, floor_z=run.floor_z,
                                   impactor_face_z=face, impactor_radius_m=imp.radius_m,
                                   contact_gap_m=gap)
        out["eps1"] = measure.axial_strain(L0, L)
        out["axial_deformation_mm"] = _mm(L0 - L)
        out["length_zero_velocity_mm"] = _mm(L)
        out["d_mm"] = _mm(st["end"]["d_m"])
        out["d_method"] = st["end"]["method"]
        notes["d_mm"] = st["end"]["note"]
        out["d0_over_d"] = measure.ratio(d0, st["end"]["d_m"])
        notes["d0_over_d"] = st["end"]["note"] or notes["d0_mm"]
        out["mushroom_profile"] = _profile_mm(st["profile"])
        notes["mushroom_profile"] = st["profile_note"]
        out["n_splashed_zero_velocity"] = st["n_splashed"]
        out["main_cluster_fraction_zero_velocity"] = st["main_fraction"]
        out["time_to_zero_velocity_s"] = float(run.events["zero_velocity_s"]
                                               - run.events["first_contact_s"])
        i_stop = i_zv + 1
    else:
        why = ("truncated: the impactor did not reach zero velocity within the explicit "
               f"impact.max_time_s = {run.limits.get('max_time_s', float('nan')):g} s "
               "(set it to auto for the full run)")
        for k in ("eps1", "axial_deformation_mm", "length_zero_velocity_mm", "d_mm",
                  "d0_over_d", "time_to_zero_velocity_s", "n_splashed_zero_velocity",
                  "main_cluster_fraction_zero_velocity"):
            out[k] = None
            notes[k] = why
        out["d_method"] = None
        out["mushroom_profile"] = {"z_mm": [], "d_mm": []}
        i_stop = None
    # the impactor's speed against its penetration over the whole loading (to the end of a
    # truncated run)
    pen, spd = measure.speed_vs_penetration(L0, height, s["impactor_vz_m_s"], i_fc, i_stop)
    out["speed_vs_penetration"] = {"penetration_mm": [_mm(p) for p in pen], "speed_m_s": spd,
                                   "reaches_zero_velocity": zv is not None}
    # the first instant the speed falls below slow_speed_fraction v0: what the final creep
    # through the last grain layers costs in time and changes in strain
    out["slow_speed_fraction"] = float(slow_fraction)
    slow = measure.first_below(s["time_s"], -s["impactor_vz_m_s"], slow_fraction * v0_m_s,
                               start=i_fc)
    if slow is None:
        for k in ("time_to_slow_speed_s", "penetration_slow_speed_mm", "eps1_slow_speed"):
            out[k] = None
            notes[k] = "the impactor's speed never fell below slow_speed_fraction x v0"
    else:
        i_slow, t_slow = slow
        L_slow = float(height[i_slow])
        out["time_to_slow_speed_s"] = float(t_slow - run.events["first_contact_s"])
        out["penetration_slow_speed_mm"] = _mm(L0 - L_slow)
        out["eps1_slow_speed"] = measure.axial_strain(L0, L_slow)
    notes.setdefault("eps1", None)
    notes.setdefault("time_to_zero_velocity_s", None)

    # final (residual) state
    pos, r, mass, bonds = _column_state(snaps["final"], nc)
    fin = measure.measure_state(pos, r, mass, bonds, slab_m=slab_m, floor_z=run.floor_z,
                                contact_gap_m=gap)
    still = run.stop_reason not in ("rest", "post_zero_window")
    L_res = fin["length_m"]
    # the same measures at the last instant of the run, whatever the run's end
    out["eps1_at_end"] = measure.axial_strain(L0, L_res)
    out["d0_over_d_at_end"] = measure.ratio(d0, fin["end"]["d_m"])
    notes["eps1_at_end"] = fin["length_note"]
    notes["d0_over_d_at_end"] = fin["end"]["note"] or notes["d0_mm"]
    out["main_cluster_speed_end_m_s"] = run.events.get("main_cluster_speed_end_m_s")
    out["impactor_in_contact_end"] = run.events.get("impactor_in_contact_end")
    if still:
        # a run stopped at max_time_s has no residual state (the impactor may still be
        # driving into the column): residual measures are undefined, not that instant's
        res_note = ("truncated: the run ended at impact.max_time_s before the impactor "
                    "separated and the column came to rest: no residual state (see *_at_end)")
        for k in ("eps1_residual", "axial_deformation_residual_mm", "d_residual_mm",
                  "d0_over_d_residual"):
            out[k] = None
            notes[k] = res_note
    else:
        out["eps1_residual"] = out["eps1_at_end"]
        out["axial_deformation_residual_mm"] = None if L_res is None else _mm(L0 - L_res)
        notes["eps1_residual"] = fin["length_note"]
        notes["axial_deformation_residual_mm"] = notes["eps1_residual"]
        out["d_residual_mm"] = _mm(fin["end"]["d_m"])
        out["d0_over_d_residual"] = out["d0_over_d_at_end"]
        notes["d0_over_d_residual"] = notes["d0_over_d_at_end"]
        if run.stop_reason == "post_zero_window":
            moving = (f"residual state at the end of the post-zero window "
                      f"({run.limits.get('post_zero_window_s', float('nan')):.3g} s after zero "
                      f"velocity); the main cluster's fastest ball still moved at "
                      f"{out['main_cluster_speed_end_m_s']:.3g} m/s")
            for k in ("eps1_residual", "d0_over_d_residual"):
                notes[k] = "; ".join(x for x in (notes.get(k), moving) if x)
    out["mushroom_profile_residual"] = _profile_mm(fin["profile"])
    out["n_splashed"] = fin["n_splashed"]
    out["splashed_mass_fraction"] = fin["splashed_mass_fraction"]
    notes["n_splashed"] = fin["splash_note"]
    out["main_cluster_fraction"] = fin["main_fraction"]

    # force, duration, energy
    fz = s["impactor_force_z_N"]
    out["peak_force_N"] = float(fz.max()) if fz.size else None
    out["peak_force_mean_N"] = float(s["impactor_force_mean_z_N"].max()) if fz.size else None
    ev = measure.contact_events(s["time_s"], np.any(
        np.stack([s["impactor_force_x_N"], s["impactor_force_y_N"], fz]) != 0.0, axis=0))
    out["impact_duration_s"] = ev["duration_s"]
    notes["impact_duration_s"] = ev["note"]
    out["n_contact_periods"] = ev["n_contact_periods"]
    out["impactor_final_vz_m_s"] = float(s["impactor_vz_m_s"][-1])
    out["coefficient_of_restitution"] = float(s["impactor_vz_m_s"][-1] / v0_m_s)
    out["energy_balance_error"] = measure.energy_balance_error(run.energy_end, run.energy_start)
    out["energy"] = en.as_dict(run.energy_end)
    out["energy_start"] = en.as_dict(run.energy_start)
    out["n_bonds_start"] = int(s["n_bonds"][0])
    out["n_bonds_end"] = int(s["n_bonds"][-1])
    out["steps"] = run.steps
    out["dt_s"] = run.dt_s
    out["wall_s"] = run.wall_s
    out["free_flight_skipped_s"] = run.free_flight_skipped_s
    out["time_first_contact_s"] = run.events["first_contact_s"]
    out["column_aratio_start"] = run.events.get("column_aratio_start")
    out["column_max_unbalanced_N_start"] = run.events.get("column_max_unbalanced_N_start")
    out["time_end_s"] = run.events["end_s"]
    for k, v in notes.items():
        out[f"{k}_note"] = v
    out["definitions"] = dict(measure.DEFINITIONS)
    return out

