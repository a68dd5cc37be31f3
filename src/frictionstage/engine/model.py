"""The dynamic model of thesis equations 25-66 for N actuators, as ``d77.m`` computes it.

State layout: :mod:`frictionstage.engine.layout` (``d77.m``'s 36 states for three actuators, then
six energy quadratures, then the model options' own states)::

    Q_INPUT_WORK          electrical input work  sum N e v  (+ the external load's work)  [J]
    Q_ELEMENT_DAMPING     element damping        sum ba v^2                               [J]
    Q_BEARING_DAMPING     bearing damping        bs (vx^2+vy^2) + b_theta omega^2 (+ bz v_zs^2)
    Q_COULOMB_FRICTION    friction dissipation that is not viscous                        [J]
    Q_VISCOUS_FRICTION    viscous friction                                                [J]
    Q_LEVER_ARM_MISMATCH  lever-arm mismatch     omega sum (lever_j - arm_j) x f_j         [J]

(each named as the energy term it integrates, ``input_work_J`` ... ``lever_arm_mismatch_J``)

The last is the power lost between equations 58-59 (stage velocity at the fixed actuator
position) and 66 (torque about the moving centre of mass): the thesis model's own
inconsistency, of order ``x_s / r_a`` (zero with ``kinematics="exact"``).

Contact of actuator ``j`` holds while its tip height ``za_j = J31 z_1j + J32 z_2j + J33
z_3j`` is at or above the gap.  The contact state (``mode``) is not decided in the
right-hand side: the integrator locates each switch as an event and passes the mode in.

The right-hand sides here (:func:`rhs_fast`, :func:`rhs_general`) are *templates*: plain
functions written for numba, compiled by :mod:`frictionstage.engine.core` once per model
configuration with the layout constants, the model options and the friction law's and
drive's kernels bound as compile-time globals.  :func:`rhs_reference` (in
:mod:`frictionstage.engine.reference`, named here too) is an independent plain-numpy
transcription of ``d77.m``.
"""

from __future__ import annotations

import math

import numpy as np

from frictionstage.drive import single_harmonic_voltages
from frictionstage.engine.kernels import RW_MATRIX, pointer_view, rhs_views
from frictionstage.engine.layout import (
    CONTACT_ALGEBRAIC,
    CONTACT_PRELOAD,
    CONTACT_STATE,
    I_FCM,
    I_FCZ,
    I_LAW,
    I_OMEGA,
    I_THETA,
    I_V,
    I_VX,
    I_VY,
    I_VZS,
    I_X,
    I_Y,
    I_Z,
    I_ZS,
    MODE_FREE,
    MODE_STICK,
    N_ACT,
    P_BA,
    P_BAUMGARTE,
    P_BS,
    P_BTH,
    P_BZ,
    P_CM,
    P_CONTACT_KIND,
    P_GAP,
    P_GRAVITY,
    P_INERTIA,
    P_INV_CM,
    P_INV_INERTIA,
    P_INV_MA,
    P_INV_MS,
    P_J,
    P_J31,
    P_KIN_EXACT,
    P_KZ,
    P_LOAD_T,
    P_LOAD_X,
    P_LOAD_Y,
    P_MA,
    P_MS,
    P_NMOD,
    P_POS,
    P_PRELOAD,
    P_RP,
    P_TRIPOD_NONLINEAR,
    Q_BEARING_DAMPING,
    Q_COULOMB_FRICTION,
    Q_ELEMENT_DAMPING,
    Q_INPUT_WORK,
    Q_LEVER_ARM_MISMATCH,
    Q_VISCOUS_FRICTION,
    ContactKind,
    StateLayout,
    n_packed,
)
from frictionstage.engine.reference import rhs_reference
from frictionstage.friction import _thesis_force
from frictionstage.kinematics import thesis_jacobian
from frictionstage.params import StageParameters

__all__ = [
    "pack_parameters",
    "rhs_fast",
    "rhs_general",
    "rhs_reference",
    "tip_heights",
    "stored_energy",
    "BAUMGARTE_RATE",
]

#: Rate of the stabilisation that keeps a sticking contact's slip at zero [1/s].
BAUMGARTE_RATE = 2e4

# Compile-time switches and kernels of the templates, bound per model configuration by
# frictionstage.engine.core; these module values (the thesis model) only keep the templates
# readable, linted and runnable as plain Python.
LAW_FORCE = _thesis_force
LAW_CONE = None
LAW_SLIP = None
DRIVE = single_harmonic_voltages
GRAPH_RHS = None  # the bond graph's generated right-hand side (frictionstage.bondgraph.plug)
STICK = False  # the friction law has a stick phase (else the sticking forces are not compiled)
STAGE_FAST = True  # the right-hand side reads only the states below I_Z and x, y
GENERAL = False  # the general model's event functions (any option, stick events)


def pack_parameters(params: StageParameters, model=None) -> np.ndarray:
    """The parameters the compiled model reads, as the flat float64 vector of
    :mod:`frictionstage.engine.layout` (slots ``P_*``)."""
    n = params.n_actuators
    P = np.zeros(n_packed(n))
    P[P_MS] = params.stage_mass
    P[P_INERTIA] = params.stage_inertia
    P[P_MA] = params.element_mass
    P[P_CM] = params.element_compliance
    P[P_NMOD] = params.transformer_modulus
    P[P_KZ] = params.contact_stiffness
    P[P_BS] = params.bearing_damping
    P[P_BTH] = params.rotational_damping
    P[P_BA] = params.element_damping
    P[P_GAP] = params.gap
    P[P_GRAVITY] = params.gravity
    P[P_PRELOAD] = params.preload
    P[P_RP] = params.tip_length
    P[P_BAUMGARTE] = BAUMGARTE_RATE
    P[P_INV_MS] = 1.0 / params.stage_mass
    P[P_INV_INERTIA] = 1.0 / params.stage_inertia
    P[P_INV_MA] = 1.0 / params.element_mass
    P[P_INV_CM] = 1.0 / params.element_compliance
    if model is not None:
        P[P_BZ] = model.vertical_damping
        P[P_LOAD_X : P_LOAD_T + 1] = model.external_load
        P[P_KIN_EXACT] = 1.0 if model.kinematics == "exact" else 0.0
        P[P_TRIPOD_NONLINEAR] = 1.0 if model.tripod == "nonlinear" else 0.0
        P[P_CONTACT_KIND] = float(ContactKind.of(model.normal_contact))
    P[P_J : P_J + 9] = thesis_jacobian(params.element_positions(), params.tip_length).ravel()
    P[P_POS : P_POS + 2 * n] = params.actuator_positions().ravel()
    return P


# ---------------------------------------------------------------------------- templates
def rhs_fast(t, y, mode, P, FP, DP, out, rw):  # pragma: no cover - compiled
    """Right-hand side of equations 25-66 with energy quadratures (the thesis model).

    For the thesis's kinematics, linear tripod and ``Fcz`` states, with a memoryless
    friction law (``LAW_FORCE``) and any drive (``DRIVE``); ``mode[j]`` is non-zero while
    actuator ``j`` is in contact.  Reads only the states below ``I_Z`` and the stage
    position (see :func:`frictionstage.engine.dop853sums.stage_sum`).  ``rw`` (the general
    model's workspace) is not used.
    """
    inv_ms = P[P_INV_MS]
    inv_inertia = P[P_INV_INERTIA]
    nmod = P[P_NMOD]
    kz = P[P_KZ]
    bs = P[P_BS]
    bth = P[P_BTH]
    ba = P[P_BA]
    j11 = P[P_J]
    j12 = P[P_J + 1]
    j13 = P[P_J + 2]
    j21 = P[P_J + 3]
    j22 = P[P_J + 4]
    j23 = P[P_J + 5]
    j31 = P[P_J + 6]
    j32 = P[P_J + 7]
    j33 = P[P_J + 8]
    inv_ma = P[P_INV_MA]
    inv_cm = P[P_INV_CM]
    c0 = math.nan  # the drive kernel's carry between actuators
    c1 = 0.0
    c2 = 0.0
    vx = y[I_VX]
    vy = y[I_VY]
    om = y[I_OMEGA]
    sum_fx = 0.0
    sum_fy = 0.0
    moment = 0.0
    p_in = 0.0
    d_el = 0.0
    d_cou = 0.0
    d_vis = 0.0
    for j in range(N_ACT):
        a = P[P_POS + 2 * j]
        b = P[P_POS + 2 * j + 1]
        base = I_V + 3 * j
        v1 = y[base]
        v2 = y[base + 1]
        v3 = y[base + 2]
        f1 = 0.0
        f2 = 0.0
        f3 = 0.0
        if mode[j] != MODE_FREE:
            vax = j11 * v1 + j12 * v2 + j13 * v3
            vay = j21 * v1 + j22 * v2 + j23 * v3
            vaz = j31 * v1 + j32 * v2 + j33 * v3
            fz = y[I_FCZ + j]
            dvx = vax - (vx - b * om)
            dvy = vay - (vy + a * om)
            fx, fy, stored, viscous = LAW_FORCE(FP, dvx, dvy, fz, kz * vaz, y, -1, out)
            f1 = j11 * fx + j21 * fy + j31 * fz
            f2 = j12 * fx + j22 * fy + j32 * fz
            f3 = j13 * fx + j23 * fy + j33 * fz
            out[I_FCZ + j] = kz * vaz
            sum_fx += fx
            sum_fy += fy
            moment += a * fy - b * fx
            d_cou += fx * dvx + fy * dvy - viscous - stored
            d_vis += viscous
        else:
            out[I_FCZ + j] = 0.0
        e1, e2, e3, c0, c1, c2 = DRIVE(t, DP, j, c0, c1, c2)
        fc = I_FCM + 3 * j
        out[base] = (-y[fc] - ba * v1 + nmod * e1 - f1) * inv_ma
        out[base + 1] = (-y[fc + 1] - ba * v2 + nmod * e2 - f2) * inv_ma
        out[base + 2] = (-y[fc + 2] - ba * v3 + nmod * e3 - f3) * inv_ma
        out[fc] = v1 * inv_cm
        out[fc + 1] = v2 * inv_cm
        out[fc + 2] = v3 * inv_cm
        zz = I_Z + 3 * j
        out[zz] = v1
        out[zz + 1] = v2
        out[zz + 2] = v3
        p_in += nmod * (e1 * v1 + e2 * v2 + e3 * v3)
        d_el += ba * (v1 * v1 + v2 * v2 + v3 * v3)
    xs = y[I_X]
    ys = y[I_Y]
    load_x = P[P_LOAD_X]
    load_y = P[P_LOAD_Y]
    load_t = P[P_LOAD_T]
    out[I_VX] = (-bs * vx + sum_fx + load_x) * inv_ms
    out[I_VY] = (-bs * vy + sum_fy + load_y) * inv_ms
    out[I_OMEGA] = (-bth * om + (-xs * sum_fy + ys * sum_fx + moment) + load_t) * inv_inertia
    out[I_X] = vx
    out[I_Y] = vy
    out[I_THETA] = om
    out[Q_INPUT_WORK] = p_in + load_x * vx + load_y * vy + load_t * om
    out[Q_ELEMENT_DAMPING] = d_el
    out[Q_BEARING_DAMPING] = bs * (vx * vx + vy * vy) + bth * om * om
    out[Q_COULOMB_FRICTION] = d_cou
    out[Q_VISCOUS_FRICTION] = d_vis
    out[Q_LEVER_ARM_MISMATCH] = om * (xs * sum_fy - ys * sum_fx)


#: The right-hand side the loop calls (bound per model configuration, as above).
RHS = rhs_fast


def rhs_entry(t, y, mode, P, FP, DP, out, rw):  # pragma: no cover - compiled
    """:data:`RHS` with ``mode``, ``P``, ``out`` and ``rw`` given as data pointers
    (:data:`~frictionstage.engine.kernels.RHS_SIG`): the address the loop calls.  Their
    lengths are this shape's, and ``out``'s that of the state ``y`` (which the general
    model's right-hand side reads: its law states are not part of its shape)."""
    RHS(
        t,
        y,
        pointer_view(mode, N_ACT),
        pointer_view(P, P_POS + 2 * N_ACT),
        FP,
        DP,
        pointer_view(out, y.shape[0]),
        pointer_view(rw, RW_MATRIX * N_ACT + 4 * N_ACT * N_ACT),
    )


def rhs_bondgraph(t, y, mode, P, FP, DP, out, rw):  # pragma: no cover - compiled
    """The right-hand side derived from the stage's bond graph (``GRAPH_RHS``, generated by
    :mod:`frictionstage.bondgraph`): the drive's voltages into ``rw.volts``, then the
    graph's equations with its own parameter vector ``FP`` (they write the states' rates
    and the six quadratures, in this layout's order)."""
    e = rhs_views(rw, N_ACT).volts
    c0 = math.nan
    c1 = 0.0
    c2 = 0.0
    for j in range(N_ACT):
        e1, e2, e3, c0, c1, c2 = DRIVE(t, DP, j, c0, c1, c2)
        e[j, 0] = e1
        e[j, 1] = e2
        e[j, 2] = e3
    GRAPH_RHS(t, y, mode, e, FP, out)


def tripod_state(z1, z2, z3, P, jac):  # pragma: no cover - compiled
    """Exact tripod Jacobian (into ``jac``, 3x3) and tip height of equations 1-3.

    ``a = alpha . z``, ``b = beta . z`` with ``alpha = J0[0] / rp``, ``beta = J0[1] / rp``;
    ``J = e_z (1,1,1)/3 + (rp/s) (I - n n^T / s^2) G`` with ``n = (a, b, 1)``, ``s = |n|``;
    height ``mean(z) - rp (a^2 + b^2) / (s (s + 1))`` (the rise of the tip above rest).
    """
    rp = P[P_RP]
    al1 = P[P_J] / rp
    al2 = P[P_J + 1] / rp
    al3 = P[P_J + 2] / rp
    be1 = P[P_J + 3] / rp
    be2 = P[P_J + 4] / rp
    be3 = P[P_J + 5] / rp
    a = al1 * z1 + al2 * z2 + al3 * z3
    b = be1 * z1 + be2 * z2 + be3 * z3
    s2 = 1.0 + a * a + b * b
    s = math.sqrt(s2)
    k = rp / s
    w1 = a * al1 + b * be1
    w2 = a * al2 + b * be2
    w3 = a * al3 + b * be3
    jac[0, 0] = k * (al1 - a * w1 / s2)
    jac[0, 1] = k * (al2 - a * w2 / s2)
    jac[0, 2] = k * (al3 - a * w3 / s2)
    jac[1, 0] = k * (be1 - b * w1 / s2)
    jac[1, 1] = k * (be2 - b * w2 / s2)
    jac[1, 2] = k * (be3 - b * w3 / s2)
    jac[2, 0] = 1.0 / 3.0 - k * w1 / s2
    jac[2, 1] = 1.0 / 3.0 - k * w2 / s2
    jac[2, 2] = 1.0 / 3.0 - k * w3 / s2
    return (z1 + z2 + z3) / 3.0 - rp * (a * a + b * b) / (s * (s + 1.0))


# Long on purpose: the right-hand side is evaluated some 160 times a cycle, and splitting
# it into calls would pass its arrays and scalars at every evaluation.
def rhs_general(t, y, mode, P, FP, DP, out, rw):  # pragma: no cover - compiled
    """Right-hand side with the model options (kinematics, tripod, normal contact, any
    friction law, external load).

    ``mode[j]``: 0 free, 1 in contact and slipping, 2 in contact and sticking (laws with a
    stick phase: the tangential force is the one that keeps the contact's slip at zero,
    found from the linear system of the contact accelerations, with Baumgarte
    stabilisation).  ``rw`` is the right-hand side's flat workspace (its named views:
    :data:`frictionstage.engine.kernels.RhsWork`); after the call it holds per contact the
    tangential force (``fx``, ``fy``), the normal force (``fz``) and the slip (``dvx``,
    ``dvy``).
    """
    ms = P[P_MS]
    inertia = P[P_INERTIA]
    ma = P[P_MA]
    cm = P[P_CM]
    nmod = P[P_NMOD]
    kz = P[P_KZ]
    bs = P[P_BS]
    bth = P[P_BTH]
    ba = P[P_BA]
    gap = P[P_GAP]
    xs = y[I_X]
    ys = y[I_Y]
    vx = y[I_VX]
    vy = y[I_VY]
    om = y[I_OMEGA]
    kin_exact = P[P_KIN_EXACT] != 0.0
    tripod_nonlinear = P[P_TRIPOD_NONLINEAR] != 0.0
    contact_kind = int(P[P_CONTACT_KIND])
    zs = 0.0
    vzs = 0.0
    if contact_kind == CONTACT_PRELOAD:
        zs = y[I_ZS]
        vzs = y[I_VZS]
    rv = rhs_views(rw, N_ACT)  # the flat buffer's named views
    # the friction law's states per contact (a run-time value: one compiled right-hand
    # side serves every law of the package)
    n_law = (y.shape[0] - I_LAW) // N_ACT
    e = rv.volts
    c0 = math.nan  # the drive kernel's carry between actuators
    c1 = 0.0
    c2 = 0.0
    for j in range(N_ACT):
        e1, e2, e3, c0, c1, c2 = DRIVE(t, DP, j, c0, c1, c2)
        e[j, 0] = e1
        e[j, 1] = e2
        e[j, 2] = e3
    jac = rv.jac
    lever = rv.lever  # the point whose stage velocity the contact sees
    arm = rv.arm  # lever arm of the torque (eq 66)
    fx = rv.fx
    fy = rv.fy
    fz = rv.fz
    dvx = rv.dvx
    dvy = rv.dvy
    base_acc = rv.base_acc
    stored = rv.stored
    viscous = rv.viscous
    p_in = 0.0
    d_el = 0.0
    n_stick = 0
    for j in range(N_ACT):
        a = P[P_POS + 2 * j]
        b = P[P_POS + 2 * j + 1]
        arm[j, 0] = a - xs
        arm[j, 1] = b - ys
        if kin_exact:
            lever[j, 0] = a - xs
            lever[j, 1] = b - ys
        else:
            lever[j, 0] = a
            lever[j, 1] = b
        bz = I_Z + 3 * j
        if tripod_nonlinear:
            height = tripod_state(y[bz], y[bz + 1], y[bz + 2], P, jac[j])
        else:
            for r in range(3):
                for c in range(3):
                    jac[j, r, c] = P[P_J + 3 * r + c]
            height = P[P_J31] * y[bz] + P[P_J31 + 1] * y[bz + 1] + P[P_J31 + 2] * y[bz + 2]
        base = I_V + 3 * j
        v1 = y[base]
        v2 = y[base + 1]
        v3 = y[base + 2]
        vax = jac[j, 0, 0] * v1 + jac[j, 0, 1] * v2 + jac[j, 0, 2] * v3
        vay = jac[j, 1, 0] * v1 + jac[j, 1, 1] * v2 + jac[j, 1, 2] * v3
        vaz = jac[j, 2, 0] * v1 + jac[j, 2, 1] * v2 + jac[j, 2, 2] * v3
        iz = -1
        if n_law > 0:
            iz = I_LAW + n_law * j
            for k in range(n_law):
                out[iz + k] = 0.0  # frozen while the contact is off
        fx[j] = 0.0
        fy[j] = 0.0
        fz[j] = 0.0
        dvx[j] = 0.0
        dvy[j] = 0.0
        stored[j] = 0.0
        viscous[j] = 0.0
        if mode[j] != MODE_FREE:
            if contact_kind == CONTACT_STATE:
                fz[j] = y[I_FCZ + j]
                fz_rate = kz * vaz
            elif contact_kind == CONTACT_ALGEBRAIC:
                fz[j] = kz * (height - gap)
                fz_rate = kz * vaz
            else:
                fz[j] = kz * (height - zs - gap)
                fz_rate = kz * (vaz - vzs)
            out[I_FCZ + j] = fz_rate
            dvx[j] = vax - (vx - lever[j, 1] * om)
            dvy[j] = vay - (vy + lever[j, 0] * om)
            if mode[j] == MODE_STICK:
                n_stick += 1
            else:
                f_x, f_y, st, vi = LAW_FORCE(FP, dvx[j], dvy[j], fz[j], fz_rate, y, iz, out)
                fx[j] = f_x
                fy[j] = f_y
                stored[j] = st
                viscous[j] = vi
        else:
            out[I_FCZ + j] = 0.0
        fc = I_FCM + 3 * j
        for i in range(3):
            v = y[base + i]
            # element acceleration without the tangential force of a sticking contact
            base_acc[3 * j + i] = (
                -y[fc + i]
                - ba * v
                + nmod * e[j, i]
                - (jac[j, 0, i] * fx[j] + jac[j, 1, i] * fy[j] + jac[j, 2, i] * fz[j])
            ) / ma
            out[fc + i] = v / cm
            out[bz + i] = v
            p_in += nmod * e[j, i] * v
            d_el += ba * v * v
    if STICK and n_stick > 0:
        stick_forces(y, mode, P, rv, om)
        for j in range(N_ACT):
            if mode[j] == MODE_STICK:
                for i in range(3):
                    base_acc[3 * j + i] -= (jac[j, 0, i] * fx[j] + jac[j, 1, i] * fy[j]) / ma
    for k in range(3 * N_ACT):
        out[I_V + k] = base_acc[k]
    sum_fx = 0.0
    sum_fy = 0.0
    torque = 0.0
    mismatch = 0.0
    d_fric = 0.0
    d_vis = 0.0
    for j in range(N_ACT):
        if mode[j] == MODE_FREE:
            continue
        sum_fx += fx[j]
        sum_fy += fy[j]
        torque += arm[j, 0] * fy[j] - arm[j, 1] * fx[j]
        mismatch += (lever[j, 0] - arm[j, 0]) * fy[j] - (lever[j, 1] - arm[j, 1]) * fx[j]
        # what the law stores (LuGre's bristles) is not dissipated
        d_fric += fx[j] * dvx[j] + fy[j] * dvy[j] - stored[j] - viscous[j]
        d_vis += viscous[j]
    load_x = P[P_LOAD_X]
    load_y = P[P_LOAD_Y]
    load_t = P[P_LOAD_T]
    out[I_VX] = (-bs * vx + sum_fx + load_x) / ms
    out[I_VY] = (-bs * vy + sum_fy + load_y) / ms
    out[I_OMEGA] = (-bth * om + torque + load_t) / inertia
    out[I_X] = vx
    out[I_Y] = vy
    out[I_THETA] = om
    # the external load's work counts as input
    out[Q_INPUT_WORK] = p_in + load_x * vx + load_y * vy + load_t * om
    out[Q_ELEMENT_DAMPING] = d_el
    bearing = bs * (vx * vx + vy * vy) + bth * om * om
    if contact_kind == CONTACT_PRELOAD:
        bearing += P[P_BZ] * vzs * vzs
        out[I_ZS] = vzs
        sum_fz = 0.0
        for j in range(N_ACT):
            sum_fz += fz[j]
        out[I_VZS] = (sum_fz - ms * P[P_GRAVITY] - P[P_PRELOAD] - P[P_BZ] * vzs) / ms
    out[Q_BEARING_DAMPING] = bearing
    out[Q_COULOMB_FRICTION] = d_fric
    out[Q_VISCOUS_FRICTION] = d_vis
    out[Q_LEVER_ARM_MISMATCH] = om * mismatch


def stick_forces(y, mode, P, rw, om):  # pragma: no cover - compiled
    """Tangential forces of the sticking contacts (into ``rw.fx``, ``rw.fy``) that hold
    their slip at zero.

    The slip rate of contact j is linear in the unknown forces ``f_k``:
    ``d(dv_j)/dt = a_tip_j - a_stage_j``, with ``a_tip_j = Jlat_j base_acc_j - Jlat_j
    Jlat_j^T f_j / Ma`` and ``a_stage_j = (Sum f - bs v)/Ms + (T / I) z x lever_j + ...``;
    setting it to ``-k dv_j`` (Baumgarte) gives a 2n x 2n linear system.  (With the
    nonlinear tripod the ``J' v`` term of the tip acceleration is left to the stabilisation.)
    """
    ms = P[P_MS]
    inertia = P[P_INERTIA]
    ma = P[P_MA]
    bs = P[P_BS]
    bth = P[P_BTH]
    k_b = P[P_BAUMGARTE]
    jac = rw.jac
    lever = rw.lever
    arm = rw.arm
    fx = rw.fx
    fy = rw.fy
    dvx = rw.dvx
    dvy = rw.dvy
    base_acc = rw.base_acc
    idx = rw.stick_index
    A = rw.stick_matrix
    rhs_v = rw.stick_rhs
    n = 0
    for j in range(N_ACT):
        if mode[j] == MODE_STICK:
            idx[n] = j
            n += 1
    # stage accelerations from the known (slipping) forces
    sfx = 0.0
    sfy = 0.0
    tq = 0.0
    for j in range(N_ACT):
        if mode[j] != MODE_FREE and mode[j] != MODE_STICK:
            sfx += fx[j]
            sfy += fy[j]
            tq += arm[j, 0] * fy[j] - arm[j, 1] * fx[j]
    ax0 = (-bs * y[I_VX] + sfx + P[P_LOAD_X]) / ms
    ay0 = (-bs * y[I_VY] + sfy + P[P_LOAD_Y]) / ms
    al0 = (-bth * om + tq + P[P_LOAD_T]) / inertia
    for r in range(2 * n):
        rhs_v[r] = 0.0
        for c in range(2 * n):
            A[r, c] = 0.0
    for p in range(n):
        j = int(idx[p])
        # tip acceleration with the sticking force set to zero
        atx = 0.0
        aty = 0.0
        for i in range(3):
            atx += jac[j, 0, i] * base_acc[3 * j + i]
            aty += jac[j, 1, i] * base_acc[3 * j + i]
        # stage-point acceleration with the sticking forces zero
        tx = -lever[j, 1]
        ty = lever[j, 0]
        asx = ax0 + al0 * tx
        asy = ay0 + al0 * ty
        if P[P_KIN_EXACT] != 0.0:
            # d/dt of (-(b - ys) om, (a - xs) om): the lever shrinks as the stage moves
            asx += y[I_VY] * om
            asy -= y[I_VX] * om
        rhs_v[2 * p] = atx - asx + k_b * dvx[j]
        rhs_v[2 * p + 1] = aty - asy + k_b * dvy[j]
        for q in range(n):
            k = int(idx[q])
            # d(a_stage_j)/d f_k = I/Ms + t_j (arm_k x .)/I
            cx = -arm[k, 1]
            cy = arm[k, 0]
            A[2 * p, 2 * q] += 1.0 / ms + tx * cx / inertia
            A[2 * p, 2 * q + 1] += tx * cy / inertia
            A[2 * p + 1, 2 * q] += ty * cx / inertia
            A[2 * p + 1, 2 * q + 1] += 1.0 / ms + ty * cy / inertia
        # d(a_tip_j)/d f_j = -Jlat Jlat^T / Ma
        for r in range(2):
            for c in range(2):
                acc = 0.0
                for i in range(3):
                    acc += jac[j, r, i] * jac[j, c, i]
                A[2 * p + r, 2 * p + c] += acc / ma
    solve_in_place(A, rhs_v, 2 * n)
    for p in range(n):
        j = int(idx[p])
        fx[j] = rhs_v[2 * p]
        fy[j] = rhs_v[2 * p + 1]


def solve_in_place(A, b, m):  # pragma: no cover - compiled
    """Solve ``A[:m, :m] x = b[:m]`` by Gaussian elimination with partial pivoting, in
    place: ``x`` into ``b[:m]``, ``A`` overwritten (the core allocates nothing).  A zero
    pivot leaves NaN in ``b``, which the step's finiteness check rejects."""
    for c in range(m):
        piv = c
        big = abs(A[c, c])
        for r in range(c + 1, m):
            if abs(A[r, c]) > big:
                big = abs(A[r, c])
                piv = r
        if big == 0.0:
            for r in range(m):
                b[r] = math.nan
            return
        if piv != c:
            for k in range(c, m):
                A[c, k], A[piv, k] = A[piv, k], A[c, k]
            b[c], b[piv] = b[piv], b[c]
        for r in range(c + 1, m):
            f = A[r, c] / A[c, c]
            if f != 0.0:
                for k in range(c, m):
                    A[r, k] -= f * A[c, k]
                b[r] -= f * b[c]
    for c in range(m - 1, -1, -1):
        acc = b[c]
        for k in range(c + 1, m):
            acc -= A[c, k] * b[k]
        b[c] = acc / A[c, c]


def contact_gap_fast(y, j, P):  # pragma: no cover - compiled
    """(tip height - gap, its rate) of actuator j on the thesis's linear tripod."""
    b = I_Z + 3 * j
    bv = I_V + 3 * j
    g = P[P_J31] * y[b] + P[P_J31 + 1] * y[b + 1] + P[P_J31 + 2] * y[b + 2] - P[P_GAP]
    gd = P[P_J31] * y[bv] + P[P_J31 + 1] * y[bv + 1] + P[P_J31 + 2] * y[bv + 2]
    return g, gd


def contact_gap_general(y, j, P, jac):  # pragma: no cover - compiled
    """(tip height - stage height - gap, its rate) of actuator j, any model option."""
    b = I_Z + 3 * j
    bv = I_V + 3 * j
    if P[P_TRIPOD_NONLINEAR] != 0.0:
        hgt = tripod_state(y[b], y[b + 1], y[b + 2], P, jac)
        rate = jac[2, 0] * y[bv] + jac[2, 1] * y[bv + 1] + jac[2, 2] * y[bv + 2]
    else:
        hgt = P[P_J31] * y[b] + P[P_J31 + 1] * y[b + 1] + P[P_J31 + 2] * y[b + 2]
        rate = P[P_J31] * y[bv] + P[P_J31 + 1] * y[bv + 1] + P[P_J31 + 2] * y[bv + 2]
    if int(P[P_CONTACT_KIND]) == CONTACT_PRELOAD:
        hgt -= y[I_ZS]
        rate -= y[I_VZS]
    return hgt - P[P_GAP], rate


def gap_fast_kernel(y, j, P, jac):  # pragma: no cover - compiled
    """The thesis model's contact gap as the loop calls it (``jac`` is not used)."""
    return contact_gap_fast(y, j, P)


def cone_kernel(fp, fx, fy, fz):  # pragma: no cover - compiled
    """The law's cone margin ``LAW_CONE`` as the loop calls it (laws with a stick phase)."""
    return LAW_CONE(fp, fx, fy, fz)


def slip_kernel(fp, dvx, dvy):  # pragma: no cover - compiled
    """The law's slip margin ``LAW_SLIP`` as the loop calls it (laws with a stick phase)."""
    return LAW_SLIP(fp, dvx, dvy)


def tip_heights(y: np.ndarray, params: StageParameters, model=None) -> np.ndarray:
    """Tip heights ``za_j`` above rest, shape ``y.shape[:-1] + (N,)`` [m] (the exact tripod
    height with ``tripod="nonlinear"``, else ``J3 . z_j``)."""
    n = params.n_actuators
    lay = StateLayout(n)
    y = np.asarray(y, dtype=float)
    z = y[..., lay.z : lay.z + 3 * n].reshape(*y.shape[:-1], n, 3)
    if model is not None and model.tripod == "nonlinear":
        from frictionstage.kinematics import jacobian_and_height

        return jacobian_and_height(params.element_positions(), params.tip_length, z)[1]
    j3 = thesis_jacobian(params.element_positions(), params.tip_length)[2]
    return z @ j3


def normal_forces(
    y: np.ndarray, mode: np.ndarray, params: StageParameters, model=None
) -> np.ndarray:
    """The applied normal contact forces, shape ``y.shape[:-1] + (N,)`` [N]: the ``Fcz``
    state (thesis) or ``kz (za - [z_s] - gap)`` (algebraic, preload) while in contact, zero
    otherwise."""
    y = np.asarray(y, dtype=float)
    lay = _layout_of(params, model)
    contact_on = np.asarray(mode) != MODE_FREE
    if model is None or model.normal_contact == "state":
        force = y[..., lay.fcz : lay.fcz + lay.n_actuators]
    else:
        zs = y[..., lay.zs][..., None] if lay.vertical else 0.0
        force = params.contact_stiffness * (tip_heights(y, params, model) - zs - params.gap)
    return np.where(contact_on, force, 0.0)


def _layout_of(params: StageParameters, model) -> StateLayout:
    if model is None:
        return StateLayout(params.n_actuators)
    return model.layout(params)


def stored_energy(
    y: np.ndarray, mode: np.ndarray, params: StageParameters, model=None
) -> np.ndarray:
    """Energy stored in the model [J]: kinetic (stage, elements), element springs, contacts
    and the friction law's states.

    The thesis's contact spring ``Fcz^2 / (2 kz)`` counts only while in contact, as the
    model applies ``Fcz`` only then.  With the algebraic or preload normal contact it is
    ``kz (za - [z_s] - gap)^2 / 2``; with ``preload`` the stage's vertical kinetic energy and
    the potential ``(Ms g + fp) z_s`` count too, and a friction law with states adds its own
    (LuGre's bristles ``Fz sigma0 |z|^2 / 2``).
    """
    y = np.asarray(y, dtype=float)
    mode = np.asarray(mode)
    lay = _layout_of(params, model)
    n = lay.n_actuators
    kin_stage = 0.5 * params.stage_mass * (y[..., lay.vx] ** 2 + y[..., lay.vy] ** 2)
    kin_stage = kin_stage + 0.5 * params.stage_inertia * y[..., lay.omega] ** 2
    kin_el = 0.5 * params.element_mass * np.sum(y[..., lay.element_slice("v")] ** 2, axis=-1)
    spring = (
        0.5 * params.element_compliance * np.sum(y[..., lay.element_slice("fcm")] ** 2, axis=-1)
    )
    contact_on = mode != MODE_FREE
    fz = normal_forces(y, mode, params, model)
    contact = np.sum(np.where(contact_on, fz**2, 0.0), axis=-1) / (2.0 * params.contact_stiffness)
    extra = 0.0
    if lay.vertical:
        zs = y[..., lay.zs]
        vzs = y[..., lay.zs + 1]
        load = params.stage_mass * params.gravity + params.preload
        extra = 0.5 * params.stage_mass * vzs**2 + load * zs
    if lay.law_states:
        law = model.law(params)
        states = y[..., lay.law : lay.law + lay.law_states * n].reshape(
            *y.shape[:-1], n, lay.law_states
        )
        extra = extra + np.sum(law.stored_energy(fz, states), axis=-1)
    return kin_stage + kin_el + spring + contact + extra
