"""Energy bookkeeping: one float64 array per simulation, indices below.

Stored (current) terms are recomputed every step; dissipated terms and the work of
external agents accumulate. The balance checked is

    E_kin + E_strain + D_dashpot + D_slip + D_bond + D_local - W_walls - W_gravity - W_fixed
    = the same sum at the start,

and its error is reported relative to the largest magnitude among the terms. Velocities are
the leapfrog mid-step ones, so the balance does not close to round-off: E_kin at
v(t + dt/2) is paired with E_strain at x(t) (an O(dt) offset while contacts are active, gone
in free flight). The dashpot work is booked to second order, as the impulses' work
F_d . (v(t - dt/2) + v(t + dt/2))/2 dt, telescoped over each contact (forces.py); Coulomb
slip and local damping are booked with v(t - dt/2), an O(dt) error that accumulates.
Measured (tests/dem/test_energy.py) at the default automatic step: 0.1 - 0.7 % on one
collision (up to 20 % with the dashpot work booked at v(t - dt/2)), 0.7 % in a small
gravity collapse (4 %); bouncing balls with friction about 0.1 % at 100 steps per contact duration,
halving with dt (the slip's booking).
"""
import numpy as np

E_KINETIC = 0      # translational + rotational, balls and clumps (J)
E_STRAIN = 1       # linear springs of all active contacts: Fn^2/2kn + |Fs|^2/2ks (J), and
                   # the rolling springs' |M_r|^2/2k_r (rolling.py; 0 with rr_fric = 0)
E_DASHPOT = 2      # dissipated by dashpots (J)
E_SLIP = 3         # dissipated by Coulomb slip, and at the rolling moment's limit (J)
E_BOND = 4         # released by bond breakage (and by zeroed unbonded shear) (J)
E_LOCAL = 5        # dissipated by local damping (J)
E_WALLS = 6        # work done on the balls by moving walls (J)
E_GRAVITY = 7      # work done by gravity (J)
E_FIXED = 8        # work done by the supports of fixed balls (J)
N_ENERGY = 9

NAMES = ("kinetic_J", "strain_J", "dashpot_J", "slip_J", "bond_J", "local_damping_J",
         "work_walls_J", "work_gravity_J", "work_fixed_J")


def new_energy():
    return np.zeros(N_ENERGY)


def balance_total(e):
    """Conserved sum (should stay at its initial value)."""
    return (e[E_KINETIC] + e[E_STRAIN] + e[E_DASHPOT] + e[E_SLIP] + e[E_BOND] + e[E_LOCAL]
            - e[E_WALLS] - e[E_GRAVITY] - e[E_FIXED])


def balance_error(e, e0):
    """Relative error of the energy balance between states with energy arrays e0 and e."""
    scale = max(np.max(np.abs(e)), np.max(np.abs(e0)), 1e-300)
    return float(abs(balance_total(e) - balance_total(e0)) / scale)


def as_dict(e):
    return {name: float(e[k]) for k, name in enumerate(NAMES)}
