"""The impact stage (soilimpact.stages.impact): impactor builders and a short impact on a tiny
synthetic column (tests/synthetic_column.py), end to end through the output files."""
import json
import math
import xml.etree.ElementTree as ET

import h5py
import numpy as np
import pytest

from soilimpact.dem import ContactParams, Simulation
from soilimpact.dem.io import load_state
from soilimpact.stages import impact as imp_mod
from soilimpact.stages.config import si
from soilimpact.stages.impact import run as impact_run

from synthetic_column import DEM, MATERIAL, lattice_column

TINY_IMPACT = {  # a small tamper for the tiny column (radius 5 mm, 8 layers of 1 mm balls)
    "impactor_shape": "clump", "impactor_radius_mm": 8.0, "impactor_thickness_mm": 4.0,
    "impactor_mass_kg": 0.003, "impactor_n_pebbles": 100, "drop_gap_mm": 50.0,
    "free_flight_skip": True, "rebuild_clearance_mm": 1.0, "max_time_s": 0.004,
    "rest_velocity_m_s": 0.005,
}

METRIC_KEYS = [
    "v0_m_s", "eps1", "eps1_residual", "axial_deformation_mm", "axial_deformation_residual_mm",
    "d0_over_d", "d0_over_d_residual", "d0_mm", "d_mm", "mushroom_profile", "n_splashed",
    "splashed_mass_fraction", "peak_force_N", "impact_duration_s", "time_to_zero_velocity_s",
    "energy_balance_error", "energy", "n_pebbles", "steps", "dt_s", "wall_s",
    "free_flight_skipped_s", "definitions",
]


@pytest.fixture(scope="module")
def column_file(tmp_path_factory):
    path = tmp_path_factory.mktemp("column") / "column.h5"
    lattice_column(path)
    return path


# ---------------------------------------------------------------- the pebble lattice
@pytest.mark.parametrize("radius, thickness, target", [(0.04, 0.02, 4319), (0.02, 0.02, 600)])
def test_pebble_lattice_fills_the_cylinder(radius, thickness, target):
    centres, rp, info = imp_mod.pebble_lattice(radius, thickness, target)
    n = centres.shape[0]
    assert n == info["n_pebbles"]
    assert abs(n - target) <= 0.01 * target          # 4326 for 4319, 605 for 600
    assert (centres[:, 2] - rp).min() == pytest.approx(0.0, abs=1e-12)       # bottom face
    assert (centres[:, 2] + rp).max() == pytest.approx(thickness, rel=1e-9)  # top face
    rho = np.hypot(centres[:, 0], centres[:, 1])
    assert (rho + rp).max() <= radius * (1 + 1e-9)
    assert (rho + rp).max() >= radius - info["spacing_m"]    # fills out to the rim
    assert np.allclose(centres[:, :2].mean(axis=0), 0.0, atol=1e-12)   # symmetric
    assert 2 * rp > info["spacing_m"] and 2 * rp > info["layer_spacing_m"]  # overlapping


def test_pebble_lattice_count_is_nearest_in_its_family():
    """No layer count / spacing of the searched lattices gets nearer the target."""
    target = 4319
    _, _, info = imp_mod.pebble_lattice(0.04, 0.02, target)
    best = abs(info["n_pebbles"] - target)
    for other in (target - best - 1, target + best + 1):
        _, _, alt = imp_mod.pebble_lattice(0.04, 0.02, other)
        assert abs(alt["n_pebbles"] - target) >= best


# ---------------------------------------------------------------- impactor in a model
def _column(path):
    sim, meta, _ = load_state(str(path))
    return sim.model, meta


def test_clump_impactor_mass_centre_face_and_bonds_kept(column_file):
    model, meta = _column(column_file)
    n_bonds = int(model.pair_bonded.sum())
    top = meta["column_top_m"]
    impact = si(dict(TINY_IMPACT, impactor_n_pebbles=300))
    imp = imp_mod.add_impactor(model, impact, top, 2.0, fric=0.02)
    sim = Simulation(model, ContactParams.from_config(si(MATERIAL)))
    sim.place_pebbles()
    m = sim.model
    assert imp.shape == "clump" and imp.n_pebbles == imp.info["n_pebbles"]
    assert abs(imp.n_pebbles - 300) <= 10
    assert m.bmass_kg[imp.body] == pytest.approx(0.003)
    assert np.all(m.mass_kg[imp.pebbles] == pytest.approx(0.003))
    nominal = 0.003 / (math.pi * 0.008 ** 2 * 0.004)          # a full cylinder's density
    # the union of pebbles is a little smaller than the cylinder (rim, face hollows)
    assert nominal < imp.info["density_kg_m3"] < nominal / 0.7
    assert m.bpos_m[imp.body, :2] == pytest.approx([0.0, 0.0], abs=1e-6)
    assert m.bpos_m[imp.body, 2] == pytest.approx(top + 0.050 + 0.002, abs=2e-5)
    assert imp.bottom_z(m) == pytest.approx(top + 0.050, abs=1e-12)
    assert imp.velocity(m) == pytest.approx([0.0, 0.0, -2.0])
    assert np.allclose(m.vel_m_s[imp.pebbles], [0.0, 0.0, -2.0])
    # the column's bonds survive adding the clump (the engine drops contact lists)
    assert int(m.pair_bonded.sum()) == n_bonds
    # principal moments near a solid cylinder's, M(3R^2 + T^2)/12 twice and M R^2 / 2 once
    # (a little less: this small clump's jagged rim lies within R), body axis 3 along z
    I = m.binertia_kg_m2[imp.body]  # noqa: E741 (the inertia tensor's usual name)
    M, Rr, T = 0.003, 0.008, 0.004
    assert I[0] == I[1] and I[2] > I[0]
    assert I[2] == pytest.approx(M * Rr ** 2 / 2, rel=0.25)
    assert I[0] == pytest.approx(M * (3 * Rr ** 2 + T ** 2) / 12, rel=0.25)
    assert m.bquat[imp.body] == pytest.approx([1, 0, 0, 0])


def test_flat_impactor_is_a_free_disc(column_file):
    model, meta = _column(column_file)
    impact = si(dict(TINY_IMPACT, impactor_shape="flat"))
    imp = imp_mod.add_impactor(model, impact, meta["column_top_m"], 3.0, fric=0.02)
    w = imp.wall
    assert imp.shape == "flat" and imp.n_pebbles == 0
    assert model.wmass_kg[w] == pytest.approx(0.003)
    assert model.wradius_m[w] == pytest.approx(0.008)
    assert model.wdir[w] == pytest.approx([0, 0, -1])
    assert imp.bottom_z(model) == pytest.approx(meta["column_top_m"] + 0.050)
    assert imp.velocity(model) == pytest.approx([0, 0, -3.0])


# ---------------------------------------------------------------- a short impact
@pytest.fixture(scope="module")
def short_impact(column_file, tmp_path_factory):
    out = tmp_path_factory.mktemp("impact")
    paths = {k: out / f for k, f in (("metrics", "metrics.json"), ("run", "run.h5"),
                                      ("xdmf", "run.xdmf"))}
    metrics = imp_mod.impact_job(column_file, 1.0, MATERIAL, TINY_IMPACT, DEM,
                                 paths["metrics"], paths["run"], paths["xdmf"], sample_steps=5)
    return metrics, paths


def test_metrics_file_has_the_contract_keys(short_impact):
    metrics, paths = short_impact
    on_disk = json.loads(paths["metrics"].read_text())
    for k in METRIC_KEYS:
        assert k in on_disk, k
        assert k in on_disk["definitions"] or k == "definitions", k
    assert on_disk["v0_m_s"] == 1.0
    assert on_disk["free_flight_skipped_s"] == pytest.approx(0.049)
    assert set(on_disk["mushroom_profile"]) == {"z_mm", "d_mm"}
    assert on_disk["n_pebbles"] == metrics["n_pebbles"] > 0
    assert set(on_disk["energy"]) >= {"kinetic_J", "strain_J", "dashpot_J"}


def test_impactor_stops_then_rebounds_sensibly(short_impact):
    metrics, paths = short_impact
    assert metrics["eps1"] is not None and 0.0 < metrics["eps1"] < 0.2
    assert metrics["time_to_zero_velocity_s"] > 0
    assert metrics["axial_deformation_mm"] == pytest.approx(
        metrics["eps1"] * metrics["column_length_mm"])
    assert metrics["peak_force_N"] > 0
    assert metrics["d0_mm"] == pytest.approx(10.0, rel=1e-6)
    assert metrics["d_mm"] >= metrics["d0_mm"] * 0.99
    assert metrics["energy_balance_error"] < 5e-3
    with h5py.File(paths["run"], "r") as f:
        ts = {k: f["timeseries"][k][()] for k in f["timeseries"]}
    vz = ts["impactor_vz_m_s"]
    assert vz[0] == pytest.approx(-1.0)
    assert vz[-1] >= 0.0 and vz[-1] <= 1.0          # stopped or rebounded, never faster
    # the bottom reached the top 1 mm after the skip, then descended monotonically
    zv = np.flatnonzero(ts["phase"] == 1)[-1]
    assert np.all(np.diff(ts["impactor_bottom_z_m"][: zv]) <= 1e-12)


def test_momentum_change_equals_contact_impulse(short_impact):
    _, paths = short_impact
    with h5py.File(paths["run"], "r") as f:
        ts = {k: f["timeseries"][k][()] for k in f["timeseries"]}
        mass = json.loads(f.attrs["impactor"])["mass_kg"]
    dp = mass * (ts["impactor_vz_m_s"][-1] - ts["impactor_vz_m_s"][0])
    from soilimpact.analysis.measure import impulse
    J = impulse(ts["time_s"], ts["impactor_force_z_N"])
    assert dp > 0
    assert J == pytest.approx(dp, rel=0.03)
    # the interval-mean force is M dv/dt by construction: its impulse is exact
    t, fm = ts["time_s"], ts["impactor_force_mean_z_N"]
    assert np.sum(fm[1:] * np.diff(t)) == pytest.approx(dp, rel=1e-9)


def test_run_file_and_xdmf(short_impact):
    metrics, paths = short_impact
    with h5py.File(paths["run"], "r") as f:
        assert f.attrs["format"] == "soilimpact-impact-run" and f.attrs["complete"] == 1
        cfg = json.loads(f.attrs["config"])
        assert cfg["impact"]["impactor_mass_kg"] == 0.003 and "column" in cfg
        assert "code_version" in f.attrs and "seed" in f.attrs
        assert set(f["snapshots"]) == {"initial", "first_contact", "zero_velocity", "final"}
        for g in f["snapshots"].values():
            assert g["pos_m"].attrs["unit"] == "m"
            assert g["displacement_m"].shape == g["pos_m"].shape
        assert f["timeseries"]["time_s"].attrs["unit"] == "s"
        assert f["timeseries"]["impactor_force_z_N"].attrs["unit"] == "N"
        n_all = f["snapshots"]["final"]["pos_m"].shape[0]
        assert n_all == metrics["n_balls"] + metrics["n_pebbles"]
    root = ET.parse(paths["xdmf"]).getroot()
    grids = root.findall(".//Grid[@GridType='Uniform']")
    names = [g.get("Name") for g in grids]
    # one temporal collection: the frames and the four named snapshots, in time order
    assert [n for n in names if not n.startswith("frame_")] == [
        "initial", "first_contact", "zero_velocity", "final"]
    times = [float(g.find("Time").get("Value")) for g in grids]
    assert times == sorted(times) and len(set(times)) == len(times)
    assert sum(n.startswith("frame_") for n in names) >= 20
    with h5py.File(paths["run"], "r") as f:
        for item in root.iter("DataItem"):
            fname, dset = item.text.strip().split(":")
            assert fname == "run.h5"
            assert dset in f
            assert item.get("Dimensions") == " ".join(map(str, f[dset].shape))
        fr = f["frames"]
        n_frames = fr["time_s"].shape[0]
        assert 50 <= n_frames < 100                # impact.min_frames .. 2 min_frames
        dt = np.diff(fr["time_s"][()])
        assert np.all(dt > 0) and dt[:-1].max() <= 1.5 * np.median(dt)  # evenly spaced
        assert fr["0000"]["pos_m"].shape == (n_all, 3) and fr["0000"]["pos_m"].dtype == np.float32
        last = fr[f"{n_frames - 1:04d}"]
        assert last.attrs["step"] == f["snapshots"]["final"].attrs["step"]
        np.testing.assert_allclose(last["pos_m"][()], f["snapshots"]["final"]["pos_m"][()],
                                   rtol=0, atol=1e-7)


def test_vtk_xdmf_reader_opens_the_frames(short_impact):
    """VTK's XDMF reader (ParaView's "XDMF Reader") opens run.xdmf with every time step."""
    vtk = pytest.importorskip("vtkmodules.vtkIOXdmf2")
    from vtkmodules.vtkCommonExecutionModel import vtkStreamingDemandDrivenPipeline as sddp
    _, paths = short_impact
    reader = vtk.vtkXdmfReader()
    reader.SetFileName(str(paths["xdmf"]))
    reader.UpdateInformation()
    times = reader.GetOutputInformation(0).Get(sddp.TIME_STEPS())
    with h5py.File(paths["run"], "r") as f:
        n_frames = f["frames"]["time_s"].shape[0]
        n_all = f["snapshots"]["final"]["pos_m"].shape[0]
    assert len(times) >= n_frames
    reader.UpdateTimeStep(times[len(times) // 2])
    out = reader.GetOutputDataObject(0)
    assert out.GetNumberOfPoints() == n_all
    assert out.GetPointData().GetArray("displacement_m").GetNumberOfComponents() == 3


def test_flat_impactor_short_impact(column_file, tmp_path):
    metrics = imp_mod.impact_job(column_file, 2.0, MATERIAL,
                                 dict(TINY_IMPACT, impactor_shape="flat"), DEM,
                                 tmp_path / "m.json", tmp_path / "r.h5", tmp_path / "r.xdmf",
                                 sample_steps=20)
    assert metrics["n_pebbles"] == 0 and metrics["impactor_shape"] == "flat"
    assert 0.0 < metrics["eps1"] < 0.2
    assert metrics["energy_balance_error"] < 5e-3


def test_free_flight_skip_changes_nothing(column_file, tmp_path):
    """The column is at rest and there is no gravity: flying the last 4 mm or jumping them
    gives the same impact (the tiny lattice column is exactly at rest)."""
    base = dict(TINY_IMPACT, drop_gap_mm=5.0, max_time_s=0.0015)
    res = {}
    for skip in (True, False):
        res[skip] = imp_mod.impact_job(column_file, 2.0, MATERIAL,
                                       dict(base, free_flight_skip=skip), DEM,
                                       tmp_path / f"m{skip}.json", tmp_path / f"r{skip}.h5",
                                       tmp_path / f"r{skip}.xdmf", sample_steps=20)
    a, b = res[True], res[False]
    assert a["free_flight_skipped_s"] == pytest.approx(0.004 / 2.0)
    assert b["free_flight_skipped_s"] == 0.0
    assert b["steps"] > a["steps"]
    assert a["time_first_contact_s"] == pytest.approx(b["time_first_contact_s"], abs=2e-6)
    for k in ("eps1", "d0_over_d", "peak_force_N", "time_to_zero_velocity_s"):
        assert a[k] == pytest.approx(b[k], rel=0.02), k


def test_a_blow_up_stops_the_study_but_is_a_recorded_result_of_a_variant(column_file, tmp_path):
    """An overlap guard of 1e-9 radii trips at the first contact: the study's job fails
    with the step and the ball ids; a sensitivity variant's job (record_blowup) writes
    outputs that say so, every measure null with the message."""
    from soilimpact.dem import BlowUpError
    dem = dict(DEM, max_overlap_fraction=1e-9)
    paths = [tmp_path / f for f in ("m.json", "r.h5", "r.xdmf")]
    with pytest.raises(BlowUpError, match=r"numerical blow-up at step \d+.*ball ids"):
        imp_mod.impact_job(column_file, 2.0, MATERIAL, TINY_IMPACT, dem, *paths, sample_steps=20)
    assert not any(p.exists() for p in paths)
    m = imp_mod.impact_job(column_file, 2.0, MATERIAL, TINY_IMPACT, dem, *paths,
                           sample_steps=20, record_blowup=True)
    saved = json.loads(paths[0].read_text())
    assert saved["stop_reason"] == m["stop_reason"] == "blowup"
    assert "ball ids" in saved["blowup_message"]
    assert saved["eps1"] is None and "blow-up" in saved["eps1_note"]
    with h5py.File(paths[1], "r") as f:
        assert f.attrs["stop_reason"] == "blowup" and f.attrs["complete"] == 0
        assert "timeseries" not in f


# ---------------------------------------------------------------- how a run ends
@pytest.fixture(scope="module")
def gas_file(tmp_path_factory):
    from synthetic_column import gas_column
    path = tmp_path_factory.mktemp("gas") / "column.h5"
    _, meta = gas_column(path)
    return path, meta


def _gas_impact(meta, **kw):
    """An impactor as heavy as the gas column (the paper's M = column mass), auto cap."""
    col = meta["config"]["column"]
    mass = col["bulk_density_kg_m3"] * math.pi * (col["radius_mm"] * 1e-3) ** 2 \
        * meta["column_top_m"]
    return dict(TINY_IMPACT, impactor_mass_kg=mass, **dict({"max_time_s": "auto"}, **kw))


def test_a_column_without_strength_is_swept_to_zero_velocity_and_the_run_ends(gas_file,
                                                                             tmp_path):
    """No contacts, no bonds: the impactor sweeps the grains away down to the floor. The
    run reaches zero velocity whatever that takes, then ends by the post-zero window or at
    rest: the grains flying off for ever do not keep it going."""
    path, meta = gas_file
    m = imp_mod.impact_job(path, 2.0, MATERIAL, _gas_impact(meta), DEM, tmp_path / "m.json",
                           tmp_path / "r.h5", tmp_path / "r.xdmf", sample_steps=50)
    assert m["max_time_auto"] and not m["truncated"]
    assert m["stop_reason"] in ("rest", "post_zero_window")
    assert m["eps1"] > 0.6                              # swept most of the way down
    assert m["time_to_zero_velocity_s"] > 0.5 * m["column_length_mm"] * 1e-3 / 2.0
    end_after_zero = m["time_end_s"] - m["time_first_contact_s"] - m["time_to_zero_velocity_s"]
    assert end_after_zero <= m["post_zero_window_s"] + 60 * m["dt_s"]
    assert m["n_splashed"] > 0.5 * m["n_balls"]         # flying grains did not hold it up
    # the speed-penetration curve covers the loading up to the zero-velocity instant
    sp = m["speed_vs_penetration"]
    assert sp["reaches_zero_velocity"]
    assert sp["speed_m_s"][0] == pytest.approx(2.0, rel=0.02)
    assert sp["penetration_mm"][-1] == pytest.approx(m["axial_deformation_mm"], abs=1e-6)
    assert sp["speed_m_s"][-1] <= 0.05 * 2.0
    # the slow-speed instant comes before zero velocity, at a smaller strain
    assert m["time_to_slow_speed_s"] <= m["time_to_zero_velocity_s"]
    assert m["eps1_slow_speed"] <= m["eps1"]


def test_a_strong_bonded_column_makes_the_impactor_bounce_and_ends_at_rest(column_file,
                                                                          tmp_path):
    strong = dict(MATERIAL, cb_tenf_N=100.0, cb_shearf_N=100.0)
    m = imp_mod.impact_job(column_file, 1.0, strong, dict(TINY_IMPACT, max_time_s="auto"),
                           DEM, tmp_path / "m.json", tmp_path / "r.h5", tmp_path / "r.xdmf",
                           sample_steps=20)
    assert m["stop_reason"] == "rest" and not m["truncated"]
    assert m["impactor_final_vz_m_s"] > 0 and not m["impactor_in_contact_end"]
    assert m["main_cluster_speed_end_m_s"] < 0.005
    assert m["eps1"] < 0.02 and m["eps1_residual"] is not None
    assert m["time_to_zero_velocity_s"] < 1e-3


def test_an_explicit_short_cap_gives_a_truncated_run_labelled_as_such(gas_file, tmp_path):
    path, meta = gas_file
    m = imp_mod.impact_job(path, 2.0, MATERIAL, _gas_impact(meta, max_time_s=2e-3), DEM,
                           tmp_path / "m.json", tmp_path / "r.h5", tmp_path / "r.xdmf",
                           sample_steps=50)
    assert m["stop_reason"] == "max_time" and m["truncated"] and not m["max_time_auto"]
    assert m["eps1"] is None and m["eps1_note"].startswith("truncated")
    assert m["eps1_residual"] is None and "truncated" in m["eps1_residual_note"]
    sp = m["speed_vs_penetration"]
    assert not sp["reaches_zero_velocity"] and len(sp["speed_m_s"]) > 10
    assert sp["speed_m_s"][-1] > 0.1 * 2.0              # cut while still moving down


def test_reaching_the_automatic_cap_fails_the_job_and_a_raised_cap_resumes(gas_file, tmp_path,
                                                                          monkeypatch):
    """An auto cap too short for the material fails the job, with what to raise; the
    checkpoint it leaves lets a run with the raised cap go on from there, to the bits of a
    run that never stopped."""
    path, meta = gas_file
    paths = [tmp_path / f for f in ("m.json", "r.h5", "r.xdmf")]
    ckpt = tmp_path / "run.ckpt.h5"
    monkeypatch.setattr(impact_run, "CAP_LENGTH_TIMES", 0.1)   # read by run.auto_max_time_s
    monkeypatch.setattr(impact_run, "CAP_TRANSIT_TIMES", 0.0)
    with pytest.raises(imp_mod.ImpactCapError, match=r"impact\.max_time_s.*resumes"):
        imp_mod.impact_job(path, 2.0, MATERIAL, _gas_impact(meta), DEM, *paths,
                           sample_steps=50, checkpoint_path=ckpt)
    assert not any(p.exists() for p in paths) and ckpt.exists()
    resumed = imp_mod.impact_job(path, 2.0, MATERIAL, _gas_impact(meta, max_time_s=1.0), DEM,
                                 *paths, sample_steps=50, checkpoint_path=ckpt)
    assert not ckpt.exists()
    ref = imp_mod.impact_job(path, 2.0, MATERIAL, _gas_impact(meta, max_time_s=1.0), DEM,
                             *[tmp_path / f"ref_{p.name}" for p in paths], sample_steps=50)
    for k in ("eps1", "time_to_zero_velocity_s", "steps", "eps1_at_end", "time_end_s"):
        assert resumed[k] == ref[k], k


def test_an_evaluation_past_the_automatic_cap_continues_to_cap_factor_times_it(
        gas_file, tmp_path, monkeypatch):
    """cap_factor (the calibration's evaluations): an impactor still moving at the automatic
    cap goes on from the checkpoint to cap_factor times the cap, within one job, to the bits
    of a run under that cap as an explicit one; too small a factor ends it truncated."""
    path, meta = gas_file
    monkeypatch.setattr(impact_run, "CAP_LENGTH_TIMES", 0.1)   # read by run.auto_max_time_s
    monkeypatch.setattr(impact_run, "CAP_TRANSIT_TIMES", 0.0)
    paths = [tmp_path / f for f in ("m.json", "r.h5", "r.xdmf")]
    m = imp_mod.impact_job(path, 2.0, MATERIAL, _gas_impact(meta), DEM, *paths,
                           sample_steps=50, checkpoint_path=tmp_path / "c.h5", cap_factor=50.0)
    assert m["stop_reason"] != "max_time" and m["eps1"] is not None
    cap_s = m["max_time_extended_to_s"]
    assert cap_s / 50.0 < m["time_to_zero_velocity_s"] < cap_s   # past the automatic cap
    ref = imp_mod.impact_job(path, 2.0, MATERIAL, _gas_impact(meta, max_time_s=cap_s), DEM,
                             *[tmp_path / f"ref_{p.name}" for p in paths], sample_steps=50)
    for k in ("eps1", "time_to_zero_velocity_s", "steps", "eps1_at_end", "time_end_s"):
        assert m[k] == ref[k], k
    short = imp_mod.impact_job(path, 2.0, MATERIAL, _gas_impact(meta), DEM,
                               *[tmp_path / f"s_{p.name}" for p in paths], sample_steps=50,
                               checkpoint_path=tmp_path / "s.h5", cap_factor=1.5)
    assert short["truncated"] and short["eps1"] is None
