"""Synthetic guide wires for the force tests, built independently of the fitted models: ctr_kinematics.beam's
closed-form tip-loaded cantilever, and beyond its end the straight part of a wire fed on through a hole, as
ctr_sim.world models the wire in the vessel.  SI units; the clamp frame at A (x along the clamp)."""
import math

import numpy as np

from ctr_kinematics.beam import solve_cantilever


def through_hole_wire(s_h, l_in, EI, rel, n, kink, spacing=20e-6, noise=None, rng=None):
    """The cantilever of length s_h [m] loaded at its end H (relative end angle rel [rad], load direction n,
    Howell's), then l_in [m] straight along the end direction turned by ``kink`` [rad]; points every ``spacing``
    [m] from the first one after A, B last.  ``noise``: a sensing.NoiseStd-like (centerline, tip_angle) added
    with ``rng``, or None.  Returns (tip angle at B [rad], B (2,), the centreline before B (N, 2), the normal
    force at H [N], the beam.Cantilever)."""
    cant = solve_cantilever(s_h, EI, rel, n)
    _, x, y = cant.shape(np.append(np.arange(spacing, s_h, spacing), s_h))
    body = np.column_stack([x, y])
    d = rel + kink
    u = np.array([math.cos(d), math.sin(d)])
    tail = body[-1] + np.outer(np.arange(spacing, l_in + 1e-12, spacing), u)
    pts = np.vstack([body, tail]) if l_in > 0 else body
    theta = d
    if noise is not None:
        pts = pts + rng.normal(0.0, noise.centerline, pts.shape)
        theta = d + rng.normal(0.0, noise.tip_angle)
    f_normal = float(cant.force @ [-math.sin(rel), math.cos(rel)])
    return theta, pts[-1].copy(), pts[:-1], f_normal, cant
