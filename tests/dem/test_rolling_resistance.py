"""Rolling resistance (PFC's ``rrlinear``: contact.rolling_resistance, rolling.py) against
closed forms, and the engine's bits with it on and off.

- The moment limit: under a steady relative rotation the moment grows as k_r dtheta, twist
  left out, and saturates at exactly rr_fric Rbar Fn (the law kernel alone).
- A sphere rolling without slip on a flat floor (a wall) and on a fixed sphere of radius
  1 m (a pair): with rr_fric = 0 it keeps its speed; with rr_fric > 0 it stops after
  t = v0 / a and s = v0^2 / 2a, a = (5/7) rr_fric g Rbar / R (a constant resisting moment
  M = rr_fric Rbar m g on a sphere, I = 2/5 m R^2: a = M / (R (m + I / R^2))). Tolerance
  0.5 %: the rolling spring's elastic phase (M reaches its limit after a rotation
  M / k_r ~ 1e-8 rad, a displacement ~ 1e-11 m) and the step (1e-4 of the stopping time)
  are far below it; on the sphere of 1 m the slope (7e-5 rad at the stop) changes a by
  0.1 % at most and Fn by (v0^2 / Rb) / g ~ 1e-5. Its energy is booked: the kinetic energy goes
  to the slip at the moment limit, the balance closes to 1e-4.
- Off by default: rr_fric = 0 through the reference loop, the serial fast path and two
  threads gives the same bits (and the golden run is unchanged, tests/dem/test_golden.py).
- On: the three paths give the same bits on a jostled box with gravity (ball-ball and
  ball-wall moments, contacts opening and closing, rebuilds), and a checkpoint resumes
  bit-identically with the moments' histories.
"""
import copy
import math
from pathlib import Path

import h5py
import numpy as np
import pytest
from numba import njit

from soilimpact.dem import ContactParams, Model, Simulation
from soilimpact.dem.contact import rolling_resistance
from soilimpact.dem.energy import balance_error
from soilimpact.dem.io import load_state, save_state
from soilimpact.stages.config import ConfigError, load_config

G = 9.81
R = 1e-3
CONFIG = Path(__file__).resolve().parents[2] / "config" / "config.yaml"


@njit
def _moment_history(n, wr, m0, fn, kr, rr_fric, rbar, dt):
    """The moment over n steps of the relative spin wr (3-vector) from m0, normal z."""
    out = np.empty((n, 5))
    mx, my, mz = m0
    for k in range(n):
        mx, my, mz, d_slip, d_rel = rolling_resistance(0.0, 0.0, 1.0, wr[0], wr[1], wr[2], mx,
                                                       my, mz, fn, kr, rr_fric, rbar, dt)
        out[k] = (mx, my, mz, d_slip, d_rel)
    return out


def test_rolling_moment_grows_as_k_r_theta_and_saturates_at_rr_fric_rbar_fn():
    kr, rbar, fn, rr_fric, dt = 6.0e-2, 0.5e-3, 0.2, 0.3, 1e-6
    wr = np.array([2.0, -1.0, 50.0])             # 50 rad/s of twist: not resisted
    limit = rr_fric * rbar * fn                  # 3e-5 N m
    n = 400
    h = _moment_history(n, wr, (0.0, 0.0, 0.0), fn, kr, rr_fric, rbar, dt)
    wb = np.array([2.0, -1.0, 0.0])
    theta = np.outer(np.arange(1, n + 1) * dt, wb)
    elastic = np.linalg.norm(kr * theta, axis=1) <= limit
    assert elastic.sum() > 100 and (~elastic).sum() > 100
    # elastic: M = -k_r theta_b, no slip
    assert np.allclose(h[elastic, :3], -kr * theta[elastic], rtol=1e-12, atol=0.0)
    assert np.all(h[elastic, 3] == 0.0)
    # beyond: |M| exactly at the limit, along -theta_b, the excess dissipated
    mags = np.linalg.norm(h[~elastic, :3], axis=1)
    assert np.allclose(mags, limit, rtol=1e-14)
    assert np.allclose(h[~elastic, :3] / mags[:, None], -wb / np.linalg.norm(wb), rtol=1e-12)
    excess = kr * np.linalg.norm(wb) * dt      # the trial's excess over the limit per step
    assert np.allclose(h[~elastic, 3][1:], limit * excess / kr, rtol=1e-9)
    assert np.all(h[:, 2] == 0.0) and np.all(h[:, 4] == 0.0)
    # not compressed: the moment is gone, its stored energy released
    m0 = (1e-5, 2e-5, 0.0)
    h0 = _moment_history(1, wr, m0, 0.0, kr, rr_fric, rbar, dt)
    assert np.all(h0[0, :4] == 0.0)
    assert h0[0, 4] == pytest.approx(0.5 * (1e-10 + 4e-10) / kr, rel=1e-14)
    # off (rr_fric = 0): identically zero
    assert np.all(_moment_history(5, wr, (0.0, 0.0, 0.0), fn, kr, 0.0, rbar, dt)[:, :3] == 0.0)


def _rolling_sphere(params, rr_fric, on_ball, v0):
    """A sphere of radius 1 mm at rest on a floor (a plane wall, or the top of a fixed
    sphere of radius 1 m), rolling along x at v0 without slip."""
    m = Model()
    rb = 1.0
    rho = 2500.0
    mass = rho * 4.0 / 3.0 * math.pi * R ** 3
    p = params(ks_over_kn=1.0, fric=0.5, rr_fric=rr_fric)
    if on_ball:
        kn = math.pi * R * R * p.emod_Pa / (R + rb)
        m.add_balls([[0.0, 0.0, -rb], [0.0, 0.0, R - mass * G / kn]], [rb, R],
                    density_kg_m3=rho, fixed=[1, 0])
        dt = 1e-5
    else:
        kn = math.pi * R * p.emod_Pa
        m.add_balls([[0.0, 0.0, R - mass * G / kn]], [R], density_kg_m3=rho)
        m.add_plane((0.0, 0.0, 0.0), (0.0, 0.0, 1.0), fric=0.5)
        dt = 5e-7
    b = m.n_balls - 1
    m.vel_m_s[b] = (v0, 0.0, 0.0)
    m.angvel_rad_s[b] = (0.0, v0 / R, 0.0)
    sim = Simulation(m, p, gravity_m_s2=(0.0, 0.0, -G), dt_s=dt, skin_m=1e-4)
    rbar = R * rb / (R + rb) if on_ball else R
    return sim, b, rbar


@pytest.mark.parametrize("on_ball", [False, True], ids=["on_a_wall", "on_a_fixed_ball"])
def test_a_rolling_sphere_stops_at_the_closed_form_distance_and_time(params, on_ball):
    v0, mu_r = 0.01, 0.1
    sim, b, rbar = _rolling_sphere(params, 0.0, on_ball, v0)
    sim.cycle(1500 if on_ball else 30000)
    # no rolling loss: on the floor v0; on top of the sphere of radius 1 m it rolls off,
    # x'' = (5/7) (g / Rb) x (small angles), so v = v0 cosh(t sqrt(5 g / 7 Rb))
    # (to 2e-4 there: the soft contact's undamped shear spring rings at about 1e-4 v0)
    v = v0 * math.cosh(sim.model.time_s * math.sqrt(5.0 * G / 7.0)) if on_ball else v0
    tol = 2e-4 if on_ball else 1e-6
    assert sim.model.vel_m_s[b, 0] == pytest.approx(v, rel=tol)
    if not on_ball:
        assert sim.model.angvel_rad_s[b, 1] == pytest.approx(v / R, rel=tol)
    assert sim.energy[3] == 0.0                                   # nothing slipped

    sim, b, rbar = _rolling_sphere(params, mu_r, on_ball, v0)
    a = 5.0 / 7.0 * mu_r * G * rbar / R
    t_stop, s_stop = v0 / a, v0 * v0 / (2.0 * a)
    sim.cycle(1)
    e0 = sim.energy.copy()                       # (the floor's spring loaded: its strain)
    chunk = max(1, int(round(t_stop / sim.dt_s / 400)))
    ts, vs = [], []
    while sim.model.time_s < 1.5 * t_stop:
        sim.cycle(chunk)
        ts.append(sim.model.time_s)
        vs.append(sim.model.vel_m_s[b, 0])
    ts, vs = np.array(ts), np.array(vs)
    # the deceleration: a straight line through v(t) while it rolls (the shear spring's
    # small oscillation, undamped here, averages out)
    rolling = vs > 0.05 * v0
    slope, v_start = np.polyfit(ts[rolling], vs[rolling], 1)
    assert -slope == pytest.approx(a, rel=5e-3)
    assert v_start / -slope == pytest.approx(t_stop, rel=5e-3)
    assert sim.model.pos_m[b, 0] == pytest.approx(s_stop, rel=5e-3)
    print(f"a {-slope:.6g} (closed form {a:.6g}), t {v_start / -slope:.6g} s ({t_stop:.6g}),"
          f" s {sim.model.pos_m[b, 0]:.6g} m ({s_stop:.6g})")
    # at rest, held by the moment (on the soft contact of the sphere, its shear spring rings)
    assert abs(sim.model.vel_m_s[b, 0]) < (2e-2 if on_ball else 1e-3) * v0
    # the kinetic energy of rolling, (1/2) m v0^2 (1 + 2/5), gone into the slip at the limit
    mass = sim.model.mass_kg[b]
    assert sim.energy[3] == pytest.approx(0.7 * mass * v0 * v0, rel=2e-3)
    assert balance_error(sim.energy, e0) < 1e-3


def _box(jostled_box, params, rng, rho, rr_fric, threads):
    m = jostled_box(rng, rho)
    p = params(fric=0.4, ks_over_kn=0.7, dp_nratio=0.2, dp_sratio=0.1, rr_fric=rr_fric)
    sim = Simulation(m, p, gravity_m_s2=(0.0, 0.0, -2000.0), skin_m=5e-5, threads=threads)
    sim.rebalance_every = 4
    return sim


def _state(sim):
    m = sim.model
    return {name: getattr(m, name) for name in m.array_fields()} | {"fmag": sim.fmag}


def _run(sim, reference):
    for n in (700, 500, 800):
        sim.cycle(n, reference=reference)
    return _state(sim)


@pytest.mark.parametrize("rr_fric", [0.0, 0.3], ids=["off", "on"])
def test_reference_serial_and_threaded_paths_give_the_same_bits(jostled_box, params, rho,
                                                                 rr_fric):
    runs = []
    for threads, reference in ((1, True), (1, False), (2, False)):
        sim = _box(jostled_box, params, np.random.default_rng(5), rho, rr_fric, threads)
        runs.append((_run(sim, reference), sim))
    ref, sim_ref = runs[0]
    assert sim_ref.n_rebuilds > 1                      # moments carried across rebuilds
    if rr_fric > 0.0:
        assert np.count_nonzero(ref["pair_rmom_N_m"].any(axis=1)) > 5
        assert np.count_nonzero(ref["wrmom_N_m"].any(axis=2)) > 3
    else:
        assert not ref["pair_rmom_N_m"].any() and not ref["wrmom_N_m"].any()
    for got, _ in runs[1:]:
        for name, want in ref.items():
            assert got[name].shape == want.shape and np.array_equal(got[name], want), name


def test_a_checkpoint_with_rolling_moments_resumes_bit_identically(jostled_box, params, rho,
                                                                   tmp_path):
    sim = _box(jostled_box, params, np.random.default_rng(6), rho, 0.3, 1)
    sim.cycle(300)
    path = tmp_path / "state.h5"
    save_state(str(path), sim)
    rebuilds = sim.n_rebuilds
    sim.cycle(1200)
    assert sim.n_rebuilds > rebuilds and sim.model.pair_rmom_N_m.any()
    sim2, _, _ = load_state(str(path))
    assert sim2.params.rr_fric == 0.3
    sim2.cycle(1200)
    a, b = _state(sim), _state(sim2)
    for name in a:
        assert np.array_equal(a[name], b[name]), name
    assert np.array_equal(sim.energy, sim2.energy) and sim.dt_s == sim2.dt_s


def test_material_rr_fric_is_off_unless_given_and_reaches_the_contact_parameters():
    cfg = load_config(CONFIG)
    assert "rr_fric" not in cfg["material"]               # the study's parameters unchanged
    assert ContactParams.from_config(cfg["material"]).rr_fric == 0.0
    on = copy.deepcopy(cfg)
    on["material"]["rr_fric"] = 0.25
    assert ContactParams.from_config(load_config(on)["material"]).rr_fric == 0.25
    on["material"]["rr_fric"] = -0.1
    with pytest.raises(ConfigError, match="material.rr_fric"):
        load_config(on)


def test_a_state_file_without_rolling_moments_loads_with_zero_histories(jostled_box, params,
                                                                        rho, tmp_path):
    """Files written before rolling resistance lack the two datasets: zero histories."""
    sim = _box(jostled_box, params, np.random.default_rng(7), rho, 0.0, 1)
    path = tmp_path / "old.h5"
    save_state(str(path), sim)
    with h5py.File(path, "a") as f:
        del f["model/pair_rmom_N_m"], f["model/wrmom_N_m"]
    m = load_state(str(path))[0].model
    assert m.pair_rmom_N_m.shape == m.pair_shear_N.shape and not m.pair_rmom_N_m.any()
    assert m.wrmom_N_m.shape == m.wshear_N.shape and not m.wrmom_N_m.any()
