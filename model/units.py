"""Unit conversions at the edges: one definition of every constant, each named one way (``A_PER_B``: multiply a
value in B by it to get A).  Inside, the model works in mm, rad, N, N*mm and MPa (SPEC, introduction)."""

import math

__all__ = ["ARCMIN_PER_RAD", "ARCSEC_PER_RAD", "DEG_PER_RAD", "RAD_PER_ARCMIN", "RAD_PER_ARCSEC", "RAD_PER_DEG",
           "UM_PER_MM", "MM_PER_UM", "NMM_PER_NM", "NM_PER_NMM", "NMM_PER_KNM",
           "NM_PER_ARCMIN_PER_NMM_PER_RAD"]

#: Angles: 1 rad = 180/pi deg = 3437.747 arcmin = 206264.8 arcsec.
DEG_PER_RAD = 180.0 / math.pi
ARCMIN_PER_RAD = 60.0 * DEG_PER_RAD
ARCSEC_PER_RAD = 3600.0 * DEG_PER_RAD
RAD_PER_DEG = math.pi / 180.0
RAD_PER_ARCMIN = RAD_PER_DEG / 60.0
RAD_PER_ARCSEC = RAD_PER_DEG / 3600.0

#: Lengths: 1 mm = 1000 um.
UM_PER_MM = 1e3
MM_PER_UM = 1e-3

#: Torques: 1 N*m = 1000 N*mm.
NMM_PER_NM = 1e3
NM_PER_NMM = 1e-3

#: N*mm per kN*m (a compliance in arcmin per kN*m at the edge).
NMM_PER_KNM = 1e3 * NMM_PER_NM

#: A torsional stiffness: N*m/arcmin per N*mm/rad (multiply a slope in N*mm/rad by it to get N*m/arcmin).
NM_PER_ARCMIN_PER_NMM_PER_RAD = NM_PER_NMM * RAD_PER_ARCMIN
