"""The model's kernels as run-time values of the one compiled loop.

The stepping loop (:mod:`frictionstage.engine.integrate`, with its phases in
:mod:`~frictionstage.engine.dop853` and :mod:`~frictionstage.engine.events`) is compiled
once for every shape of model.  What differs between shapes reaches it as numbers: the
:data:`Shape` in its :data:`~frictionstage.engine.integrate.LoopConfig` holds the state
layout's offsets, the switches (thesis right-hand side, general events, stick phase) and
the machine addresses of the shape's kernels, compiled per shape by
:mod:`frictionstage.engine.core`:

- the right-hand side ``rhs(t, y, mode, P, FP, DP, out, rw)`` (``rw`` is one flat buffer of
  the general model's per-contact quantities, :data:`RhsWork`), called through its entry
  :func:`~frictionstage.engine.model.rhs_entry`, which takes the arrays as data pointers
  (:data:`RHS_SIG`);
- the contact gap ``gap(y, j, P, jac) -> (tip height - gap, rate)`` (:data:`GAP_SIG`);
- the friction law's cone and slip margins ``cone(FP, fx, fy, fz)``, ``slip(FP, dvx, dvy)``
  (:data:`CONE_SIG`, :data:`SLIP_SIG`);
- and, compiled once for every shape but only when a shape first needs them, the general
  model's event functions of :mod:`frictionstage.engine.events` (the root finder on the
  dense output, the stick-slip candidates and switch): a shape of the thesis's model never
  compiles them.

The loop calls them through the address (:func:`jit_address`) with numba's own calling
convention, as numba calls a first-class function: an address is a plain integer, so a
call into the loop unboxes nothing more than before and the loop's compiled code is the
same for every shape (cached once on disk).  The templates below (:func:`rhs_call` and the
others) are inlined into the loop's phases.
"""

from __future__ import annotations

from collections import namedtuple
from typing import Any

import numpy as np
from numba import njit, types
from numba.core import cgutils
from numba.core.errors import TypingError
from numba.extending import intrinsic
from numba.np.arrayobj import make_array, populate_array

from frictionstage.engine.layout import P_GAP, P_J31

__all__ = [
    "Shape",
    "RHS_SIG",
    "data_pointer",
    "pointer_view",
    "GAP_SIG",
    "CONE_SIG",
    "SLIP_SIG",
    "caller",
    "caller_of",
    "array_at",
    "table_row",
    "jit_address",
    "make_rhs_work",
    "rhs_views",
    "rhs_work_size",
    "RhsWork",
]

Shape = namedtuple(
    "Shape",
    [
        "rhs",  # address of the right-hand side
        "gap",  # address of the contact gap
        "cone",  # address of the law's cone margin (0: the law has no stick phase)
        "slip",  # address of the law's slip margin (0: the law has no stick phase)
        "root",  # address of the general model's event root finder (0: not general)
        "fcand",  # address of the stick-slip candidates (0: no stick phase)
        "fswitch",  # address of the stick-slip switch (0: no stick phase)
        "release",  # address of the release of stuck contacts (0: no stick phase)
        "fast",  # the thesis's right-hand side (RHS_FAST_SIG; reads the states below i_z)
        "general",  # the general model's event functions (sampled on the dense output)
        "stick",  # the friction law has a stick phase
        "i_v",  # offset of the element velocities
        "i_z",  # offset of the element elongations
        "i_x",  # offset of the stage pose (x, y, theta)
        "n_phys",  # states of the thesis model (6 + 10 N)
        "n_core",  # physical states and quadratures
        "i_law",  # offset of the friction law's states (-1: none)
        "n_law",  # the law's states per contact
    ],
)
"""What the compiled loop knows of a model's shape (plain integers and booleans)."""


RhsWork = namedtuple(
    "RhsWork",
    [
        "fx", "fy", "fz",  # (N) tangential and normal force per contact [N]
        "dvx", "dvy",  # (N) slip per contact [m/s]
        "stored", "viscous",  # (N) the law's stored and viscous power per contact [W]
        "volts",  # (N, 3) element voltages
        "jac",  # (N, 3, 3) tripod Jacobian per actuator
        "lever",  # (N, 2) the point whose stage velocity the contact sees
        "arm",  # (N, 2) lever arm of the torque
        "base_acc",  # (3N) element accelerations without the sticking forces
        "stick_index",  # (N) the sticking contacts (whole numbers)
        "stick_rhs",  # (2N) the sticking forces' linear system: its right-hand side
        "stick_matrix",  # (2N, 2N) and its matrix
    ],
)  # fmt: skip
"""The general right-hand side's per-contact quantities: views into one flat buffer (the
``rw`` every right-hand side takes, :func:`make_rhs_work`), made by :func:`rhs_views`."""

#: Where each :data:`RhsWork` member starts in the flat buffer, in multiples of ``N``
#: (the members before ``stick_matrix``; it follows them, 4 N^2 long).
RW_FX, RW_FY, RW_FZ, RW_DVX, RW_DVY, RW_STORED, RW_VISCOUS = range(7)
RW_VOLTS, RW_JAC, RW_LEVER, RW_ARM, RW_BASE, RW_INDEX, RW_STICK_RHS, RW_MATRIX = (
    7, 10, 19, 21, 23, 26, 27, 29,
)  # fmt: skip


def rhs_work_size(na: int) -> int:
    """Length of the flat right-hand side buffer of ``na`` actuators."""
    return RW_MATRIX * na + 4 * na * na


def make_rhs_work(na: int) -> np.ndarray:
    """The flat right-hand side buffer of ``na`` actuators (zeros)."""
    return np.zeros(rhs_work_size(na))


def _view_codegen(ndim: int) -> Any:
    """The code of ``view(a, n0, ...)``: the C-contiguous 1-D array ``a`` seen as an
    ``ndim``-dimensional C-contiguous array of that shape, without a copy or a size check
    (the caller passes a shape of ``a.size`` elements)."""

    def codegen(context, builder, signature, args):  # pragma: no cover - compiled
        out_type = signature.return_type
        src = make_array(signature.args[0])(context, builder, args[0])
        out = make_array(out_type)(context, builder)
        itemsize = context.get_constant(
            types.intp, context.get_abi_sizeof(context.get_data_type(out_type.dtype))
        )
        shape = [context.cast(builder, v, t, types.intp) for v, t in
                 zip(args[1:], signature.args[1:], strict=True)]  # fmt: skip
        strides = [itemsize]
        for n in reversed(shape[1:]):
            strides.insert(0, builder.mul(strides[0], n))
        populate_array(out, data=src.data, shape=shape, strides=strides, itemsize=itemsize,
                       meminfo=src.meminfo, parent=src.parent)  # fmt: skip
        if context.enable_nrt:
            context.nrt.incref(builder, signature.args[0], args[0])
        return out._getvalue()

    return codegen


# numba's reshape checks and computes as it goes (about 20 ns a call), which the general
# right-hand side would pay five times on each evaluation; these views cost nothing.
@intrinsic
def _view_2d(typingctx, a, n0, n1):  # pragma: no cover - compiled
    return types.Array(a.dtype, 2, "C")(a, n0, n1), _view_codegen(2)


@intrinsic
def _view_3d(typingctx, a, n0, n1, n2):  # pragma: no cover - compiled
    return types.Array(a.dtype, 3, "C")(a, n0, n1, n2), _view_codegen(3)


@njit(inline="always")
def rhs_views(w, na):  # pragma: no cover - compiled
    """The :data:`RhsWork` views of the flat buffer ``w`` of ``na`` actuators."""
    return RhsWork(
        w[RW_FX * na : RW_FY * na],
        w[RW_FY * na : RW_FZ * na],
        w[RW_FZ * na : RW_DVX * na],
        w[RW_DVX * na : RW_DVY * na],
        w[RW_DVY * na : RW_STORED * na],
        w[RW_STORED * na : RW_VISCOUS * na],
        w[RW_VISCOUS * na : RW_VOLTS * na],
        _view_2d(w[RW_VOLTS * na : RW_JAC * na], na, 3),
        _view_3d(w[RW_JAC * na : RW_LEVER * na], na, 3, 3),
        _view_2d(w[RW_LEVER * na : RW_ARM * na], na, 2),
        _view_2d(w[RW_ARM * na : RW_BASE * na], na, 2),
        w[RW_BASE * na : RW_INDEX * na],
        w[RW_INDEX * na : RW_STICK_RHS * na],
        w[RW_STICK_RHS * na : RW_MATRIX * na],
        _view_2d(w[RW_MATRIX * na : RW_MATRIX * na + 4 * na * na], 2 * na, 2 * na),
    )


@njit(inline="always")
def contact_force(w, j, na):  # pragma: no cover - compiled
    """(fx, fy, fz) of contact j from the flat buffer ``w`` after a right-hand side."""
    return w[RW_FX * na + j], w[RW_FY * na + j], w[RW_FZ * na + j]


@njit(inline="always")
def contact_slip(w, j, na):  # pragma: no cover - compiled
    """(dvx, dvy) of contact j from the flat buffer ``w`` after a right-hand side."""
    return w[RW_DVX * na + j], w[RW_DVY * na + j]


_VEC = types.float64[::1]
_FPTR = types.CPointer(types.float64)
_IPTR = types.CPointer(types.int64)
#: What the loop calls by address: a shape's right-hand side through its entry
#: (:func:`~frictionstage.engine.model.rhs_entry`), ``(t, y, mode, P, FP, DP, out, rw)``
#: with ``mode``, ``P``, ``out`` and ``rw`` as data pointers, the state and the law's and
#: drive's vectors (whose lengths vary) as arrays: 26 machine words, where seven arrays
#: would be 49, most of them passed on the stack at each of the 160 evaluations of a cycle.
RHS_SIG = types.void(types.float64, _VEC, _IPTR, _FPTR, _VEC, _VEC, _FPTR, _FPTR)
GAP_SIG = types.UniTuple(types.float64, 2)(_VEC, types.int64, _VEC, types.float64[:, ::1])
CONE_SIG = types.float64(_VEC, types.float64, types.float64, types.float64)
SLIP_SIG = types.float64(_VEC, types.float64, types.float64)


def jit_address(dispatcher: Any, sig: Any) -> int:
    """The address of ``dispatcher`` compiled (or loaded from its cache) for ``sig``, in
    numba's calling convention: what the loop calls."""
    dispatcher.compile(sig)
    cres = dispatcher.overloads[tuple(sig.args)]
    return int(cres.library.get_pointer_to_function(cres.fndesc.llvm_func_name))


def _direct_call(target: Any) -> Any:
    """The code of a call, in numba's calling convention, of the compiled function of
    signature ``target`` at the address that is the call's first argument."""

    def codegen(context, builder, signature, values):  # pragma: no cover - compiled
        fnty = context.call_conv.get_function_type(target.return_type, target.args)
        ptr = builder.inttoptr(values[0], fnty.as_pointer())
        status, res = context.call_conv.call_function(
            builder, ptr, target.return_type, target.args, values[1:]
        )
        with cgutils.if_unlikely(builder, status.is_error):
            context.call_conv.return_status_propagate(builder, status)
        return res

    return target.return_type(types.int64, *target.args), codegen


def _call_intrinsic(typing: Any, n_args: int) -> Any:
    """An intrinsic ``call(address, a0, ..., a{n_args-1})`` typed by ``typing(args)``."""
    names = ", ".join(f"a{k}" for k in range(n_args))
    scope: dict[str, Any] = {"_typing": typing}
    exec(  # noqa: S102 - our own source: a function of n_args named arguments
        f"def call(typingctx, addr, {names}):\n    return _typing(({names},))\n", scope
    )
    return intrinsic(scope["call"])


def caller(sig: Any, n_args: int) -> Any:
    """An intrinsic ``call(address, a0, ..., a{n_args-1})`` that calls the compiled function
    at ``address`` (numba's calling convention) with signature ``sig`` (or the signature
    ``sig()`` returns, found when a function that calls is first compiled).

    numba's own first-class function call would do the same, but also compiles at every
    call a fallback through the Python interpreter (for functions without a compiled
    address), which makes each call site's code several times larger; the addresses here
    are always compiled functions."""
    found: list = []

    def typing(args: tuple) -> Any:
        if not found:
            found.append(sig() if callable(sig) else sig)
        return _direct_call(found[0])

    return _call_intrinsic(typing, n_args)


def caller_of(return_type: Any, n_args: int) -> Any:
    """An intrinsic ``call(address, a0, ..., a{n_args-1})`` like :func:`caller`, for a
    function returning ``return_type`` that takes exactly the types of the call's
    arguments (the caller passes an address compiled for them)."""
    return _call_intrinsic(lambda args: _direct_call(return_type(*args)), n_args)


#: Columns of a row of an address table (:func:`array_at`): the data's address and up to
#: three extents.
TABLE_COLUMNS = 4


def array_at(dtype: Any, ndim: int) -> Any:
    """An intrinsic ``at(table, row)``: the C-contiguous ``ndim``-dimensional array of
    ``dtype`` whose data address and extents are row ``row`` of the int64 array ``table``
    (:data:`TABLE_COLUMNS` a row), without an owner: the caller keeps the array alive and
    in place while the view is used.  A call into compiled code then unboxes one table
    instead of every array (about 80 ns each)."""
    aryty = types.Array(dtype, ndim, "C")

    def at(typingctx, table, row):  # pragma: no cover - compiled
        def codegen(context, builder, signature, args):
            tab = make_array(signature.args[0])(context, builder, args[0])
            first = builder.mul(
                context.cast(builder, args[1], signature.args[1], types.intp),
                context.get_constant(types.intp, TABLE_COLUMNS),
            )

            def column(i):
                at_i = builder.add(first, context.get_constant(types.intp, i))
                return builder.load(builder.gep(tab.data, [at_i]))

            data_type = context.get_data_type(dtype)
            itemsize = context.get_constant(types.intp, context.get_abi_sizeof(data_type))
            shape = [column(1 + d) for d in range(ndim)]
            strides = [itemsize]
            for n in reversed(shape[1:]):
                strides.insert(0, builder.mul(strides[0], n))
            out = make_array(aryty)(context, builder)
            populate_array(out, data=builder.inttoptr(column(0), data_type.as_pointer()),
                           shape=shape, strides=strides, itemsize=itemsize,
                           meminfo=None)  # fmt: skip
            return out._getvalue()

        return aryty(table, row), codegen

    at.__name__ = f"at_{dtype}_{ndim}d"
    return intrinsic(at)


def table_row(a: np.ndarray) -> list[int]:
    """The :func:`array_at` row of the array ``a`` (C-contiguous, at most 3-D)."""
    if not a.flags.c_contiguous or not a.flags.writeable or not a.flags.aligned or a.ndim > 3:
        raise ValueError(f"not a writable aligned C-contiguous array of at most 3-D: {a!r}")
    return [a.ctypes.data, *a.shape, *([0] * (TABLE_COLUMNS - 1 - a.ndim))]


AT_F1 = array_at(types.float64, 1)
AT_F2 = array_at(types.float64, 2)
AT_F3 = array_at(types.float64, 3)
AT_C1 = array_at(types.complex128, 1)
AT_C2 = array_at(types.complex128, 2)
AT_I1 = array_at(types.int64, 1)
AT_I2 = array_at(types.int64, 2)
AT_B1 = array_at(types.boolean, 1)


CALL_RHS = caller(RHS_SIG, 8)
#: The loop (:func:`~frictionstage.engine.integrate.advance`, returning its status and the
#: samples and events it wrote) at an address compiled for the call's argument types.
CALL_ADVANCE = caller_of(types.UniTuple(types.int64, 3), 6)
CALL_GAP = caller(GAP_SIG, 4)
CALL_CONE = caller(CONE_SIG, 4)
CALL_SLIP = caller(SLIP_SIG, 3)


# ---------------------------------------------------------------------------- templates
@intrinsic
def data_pointer(typingctx, arr):
    """The address of a C-contiguous array's first element, as a typed pointer (the array
    must stay alive while it is used); any other array is refused when the caller
    compiles."""
    if not isinstance(arr, types.Array) or arr.layout != "C":
        raise TypingError(f"data_pointer: expected a C-contiguous array, got {arr}")
    sig = types.CPointer(arr.dtype)(arr)

    def codegen(context, builder, signature, args):  # pragma: no cover - compiled
        return make_array(signature.args[0])(context, builder, args[0]).data

    return sig, codegen


@intrinsic
def pointer_view(typingctx, ptr, n):
    """The C-contiguous 1-D array of ``n`` elements at the typed pointer ``ptr``, without
    an owner (as :func:`array_at`: the caller keeps the data alive while it is used), so
    that a kernel compiled without numba's runtime can take it."""
    aryty = types.Array(ptr.dtype, 1, "C")

    def codegen(context, builder, signature, args):  # pragma: no cover - compiled
        data_type = context.get_data_type(ptr.dtype)
        itemsize = context.get_constant(types.intp, context.get_abi_sizeof(data_type))
        length = context.cast(builder, args[1], signature.args[1], types.intp)
        out = make_array(aryty)(context, builder)
        populate_array(out, data=args[0], shape=[length], strides=[itemsize],
                       itemsize=itemsize, meminfo=None)  # fmt: skip
        return out._getvalue()

    return aryty(ptr, n), codegen


def rhs_call(t, y, mode, cfg, out, rw):  # pragma: no cover - compiled
    """``out = RHS(t, y)`` in ``mode``: the shape's right-hand side (by its entry,
    :data:`RHS_SIG`)."""
    CALL_RHS(cfg.shape.rhs, t, y, data_pointer(mode), data_pointer(cfg.P), cfg.FP, cfg.DP,
             data_pointer(out), data_pointer(rw))  # fmt: skip


def gap_call(y, j, cfg, jac):  # pragma: no cover - compiled
    """(tip height - gap, its rate) of actuator j (``jac``: a 3x3 scratch): the thesis
    model's linear tripod here, any other model's by its kernel."""
    sh = cfg.shape
    if sh.fast:
        P = cfg.P
        b = sh.i_z + 3 * j
        bv = sh.i_v + 3 * j
        g = P[P_J31] * y[b] + P[P_J31 + 1] * y[b + 1] + P[P_J31 + 2] * y[b + 2] - P[P_GAP]
        gd = P[P_J31] * y[bv] + P[P_J31 + 1] * y[bv + 1] + P[P_J31 + 2] * y[bv + 2]
        return g, gd
    return CALL_GAP(sh.gap, y, j, cfg.P, jac)


def cone_call(cfg, fx, fy, fz):  # pragma: no cover - compiled
    """The law's cone margin ``mu_s fz - |f|`` (laws with a stick phase)."""
    return CALL_CONE(cfg.shape.cone, cfg.FP, fx, fy, fz)


def slip_call(cfg, dvx, dvy):  # pragma: no cover - compiled
    """The law's slip margin ``|dv| - v_stick`` (laws with a stick phase)."""
    return CALL_SLIP(cfg.shape.slip, cfg.FP, dvx, dvy)
