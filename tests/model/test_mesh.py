"""Tests of model/mesh.py: pin positions, flank numbering and force arms (SPEC section 0).

The force arm is checked against an independent geometric derivation: the contact normal of
pin j passes through the pin centre C_j and the pitch point P on O_p O_c at distance a*z_p from
O_p (SPEC section 5), so the arm about O_c is the distance from O_c to the line P C_j.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from topomod.model import mesh


def test_mesh_angles_and_pin_centres(seed):
    """SPEC section 0: pin i at O_p + r_p (sin phi_i, cos phi_i), O_p = (0, -a), phi_i = 2 pi i/z_p + psi."""
    g = seed.gear
    psi = 0.0123
    phi = mesh.mesh_angles(40, psi)
    np.testing.assert_allclose(phi, 2 * np.pi * np.arange(40) / 40 + psi, rtol=0, atol=1e-15)
    x, y = mesh.pin_centres(g, psi)
    np.testing.assert_allclose(np.hypot(x, y + 2.2), 114.5, rtol=1e-15)
    # clockwise from +y seen from +z: pin 10 (90 deg) lies on +x of O_p
    x0, y0 = mesh.pin_centres(g, 0.0)
    assert x0[10] == pytest.approx(114.5, rel=1e-15) and y0[10] == pytest.approx(-2.2, abs=1e-12)
    assert y0[0] == pytest.approx(114.5 - 2.2, rel=1e-15)


def test_flank_numbering_at_zero_phase():
    """SPEC section 0: at psi = 0 the right-flank pins are i = 1..19, the left 21..39; 0 and 20 mesh with neither."""
    flank = mesh.flank_of(mesh.mesh_angles(40, 0.0))
    assert np.flatnonzero(flank == 1).tolist() == list(range(1, 20))
    assert np.flatnonzero(flank == -1).tolist() == list(range(21, 40))
    assert np.flatnonzero(flank == 0).tolist() == [0, 20]


def test_flank_numbering_off_root_and_tip():
    """A pin 1e-12 rad past the root or tip is on neither flank; 1e-9 rad past, it is (SPEC tolerance 1e-12)."""
    assert mesh.flank_of(np.array([5e-13, np.pi - 5e-13, np.pi + 5e-13, 2 * np.pi - 5e-13])).tolist() == [0, 0, 0, 0]
    assert mesh.flank_of(np.array([1e-9, np.pi - 1e-9, np.pi + 1e-9, 2 * np.pi - 1e-9])).tolist() == [1, 1, -1, -1]


@pytest.mark.parametrize("psi", [0.0, 0.04, 0.11, 1.0])
def test_force_arm_is_distance_to_the_contact_normal(seed, psi):
    """l_j = r'_c sin phi_j / sqrt(S_j) equals the signed distance from O_c to the line P C_j.

    Derivation: P = (0, a z_c) in the crank frame (O_p = (0, -a) plus a z_p along +y), so the line
    P C_j has distance |P x C_j| / |C_j - P| from the origin.  Sign: the reaction of a right-flank
    pin on the disc, a unit force along -n_j (n_j = (C_j - P)/|C_j - P| points from the disc into
    the pin), has the counter-clockwise moment +l_j about O_c, the one that balances a clockwise disc
    torque (SPEC: positive torque closes the right flank, sum F_i l_i = T_c).
    Tolerance 1e-12 relative: both sides are a few floating-point operations on numbers of order 100.
    """
    g = seed.gear
    cx, cy = mesh.pin_centres(g, psi)
    px, py = 0.0, 2.2 * 39
    nx, ny = cx - px, cy - py
    norm = np.hypot(nx, ny)
    np.testing.assert_allclose(norm, 114.5 * np.sqrt(mesh.shape_factor(g.k1, mesh.mesh_angles(40, psi))), rtol=1e-13)
    # counter-clockwise moment x*Fy - y*Fx of F = -n applied at P (any point of the line gives the same)
    moment_ccw = px * (-ny / norm) - py * (-nx / norm)
    arm = mesh.force_arm(g, mesh.mesh_angles(40, psi))
    np.testing.assert_allclose(arm, moment_ccw, rtol=1e-12, atol=1e-12)


def test_force_arm_largest_at_phi0(seed):
    """SPEC section 2: the arm is largest at phi0 = arccos K1 where it equals r'_c = a z_c."""
    g = seed.gear
    assert mesh.force_arm(g, g.phi0) == pytest.approx(85.8, rel=1e-14)
    phi = np.linspace(0, 2 * np.pi, 100001)
    arm = mesh.force_arm(g, phi)
    assert np.max(np.abs(arm)) <= 85.8 * (1 + 1e-14)
    assert np.all(np.sign(arm[1:50000]) == 1) and np.all(np.sign(arm[50001:-1]) == -1)


def test_batch_columns(seed):
    """A batch parameter (S,) against z_p pins gives (S, z_p), row by row the scalar result."""
    from topomod.model.params import Gear

    ecc = np.array([1.5, 2.2, 2.6])
    g = Gear(pins=40, teeth=39, pin_circle_radius=114.5, pin_radius=3.0, eccentricity=ecc, face_width=10.0)
    phi = mesh.mesh_angles(40, np.array([0.0, 0.01, 0.02]))
    assert phi.shape == (3, 40)
    arm = mesh.force_arm(g, phi)
    for s in range(3):
        gs = Gear(pins=40, teeth=39, pin_circle_radius=114.5, pin_radius=3.0, eccentricity=ecc[s], face_width=10.0)
        np.testing.assert_array_equal(arm[s], mesh.force_arm(gs, phi[s]))


def test_phase_grid():
    """Equally spaced phases over one mesh period [0, 2 pi/z_p)."""
    grid = mesh.phase_grid(40, 8)
    np.testing.assert_allclose(grid, np.arange(8) * 2 * math.pi / 40 / 8, rtol=0, atol=1e-16)
