"""The numba backend of a generated mechanism module (symcal emit --backend numba): numba's import
(BACKEND, numpy fallback with a warning), the compile helpers (_jit, the cache), _nb_sincos, the
complements of the passive twists per lane, and identification_matrix on the compiled code.
Imports numba (the one runtime module that does), only when it runs: embedded only for --backend numba.

Embedded verbatim, below the marker line, into every generated mechanism module that needs it;
the imports above the marker name what the generated module binds elsewhere.
"""

import sys
import warnings

import numpy as np

from symcal.runtime.generated import (
    PARAMETERS, _LIMB_KEYS, _NB_FREE, _NB_FUNCTIONS, _NB_ROTATIONS, _NB_VALUES, _nb_failure,
)
from symcal.runtime.closure import _CHUNK, _LIMB_RCOND, _joint_batch

# --- generated modules embed everything below this line verbatim (symcal.emit.module.runtime_body) ---

# --------------------------------------------------------------------------------------
# Compiled backend (numba): identification_matrix by blocks of configurations
# --------------------------------------------------------------------------------------
# The numba functions below compute, for a block of _NB_LANES configurations at a
# time, what _identification_block computes for a block, in lane-major scratch (one
# configuration per SIMD lane: loops over the lanes that LLVM vectorizes): the twist
# kernels (the same sympy expressions; the terms in nominal dimensions only are
# evaluated once per call; cos and sin of the joints by _nb_sincos), the complement
# of each limb's passive twists (closed form for S-ending limbs, else Householder QR
# lane by lane), the wrench matrix in base coordinates and the projections, W^{-T}
# (LU with partial pivoting: |det W| is the product of the pivots; (W^T)^+ by
# Householder QR, per configuration, for an overconstrained mechanism); then, per
# configuration, G written straight into ``out``.  Singular limbs and
# dependent wrenches are detected with the same thresholds (_LIMB_RCOND,
# _WRENCH_DET_MIN) and reported with the same messages: the compiled loop finishes
# the block of _CHUNK configurations of the first failure and records which
# configurations failed how; identification_matrix raises as the numpy code does for
# that block.  Compiled at the first call (some seconds).  When the module is imported
# by its name (it is in sys.modules: ``import name``, importlib.import_module), the
# machine code is cached (numba.njit(cache=True)) in __pycache__ beside this file, or
# in numba's user cache directory where that cannot be written; it is compiled in
# every process where neither can be written, for a module without a source file, and
# for one loaded without registering it in sys.modules (numba needs the module's name
# to load a cache).  A cache numba fails to load (e.g. written by the same file under
# another module name) is dropped with a warning: the code is compiled again, uncached.

try:
    import numba as _numba
except ImportError:  # numba not installed (or not importable with this numpy)
    _numba = None
    warnings.warn(
        "numba is not importable: this module's identification_matrix and forward_kinematics run their numpy code "
        "(pip install 'symcal[numba]', or numba>=0.60)",
        RuntimeWarning,
        stacklevel=2,
    )

#: The code identification_matrix and forward_kinematics run: "numba", or "numpy" where numba is not importable.
BACKEND = "numpy" if _numba is None else "numba"


#: Whether numba caches the compiled code: only for a module in sys.modules by its name.
_NB_CACHE = _numba is not None and getattr(sys.modules.get(__name__), "__dict__", None) is globals()


def _jit(function, inline="never", nrt=True):
    """``numba.njit(cache=_NB_CACHE)`` (numpy's error model: division by zero gives inf/NaN,
    as in the numpy code); uncached where numba finds no cache directory it can write;
    the plain function without numba (never called then).  ``inline="always"``: inlined
    into its callers; ``nrt=False``: compiled without numba's reference counting (the
    function must allocate nothing; numba refuses to compile it otherwise)."""
    if _numba is None:
        return function
    try:
        return _numba.njit(cache=_NB_CACHE, error_model="numpy", inline=inline, _nrt=nrt)(function)
    except RuntimeError:  # "cannot cache function ...: no locator available for file ..."
        return _numba.njit(error_model="numpy", inline=inline, _nrt=nrt)(function)


def _jit_inline(function):
    """_jit, inlined into its callers (small helpers of the loops)."""
    return _jit(function, inline="always")


def _jit_plain(function):
    """_jit without numba's reference counting (NRT: atomic increments and decrements of
    every array passed to a call, which keep LLVM from vectorizing a loop that calls):
    for the functions that allocate nothing."""
    return _jit(function, nrt=False)


#: Configurations per lane block: the stages up to W^T and the projections run over the
#: lanes of a block in loops LLVM vectorizes (one configuration per SIMD lane).
_NB_LANES = 64
#: Configurations ahead whose rows of ``out`` _nb_identification prefetches for writing.
_NB_AHEAD = 8
if _CHUNK % _NB_LANES:  # a failing block of _CHUNK ends with a lane block
    raise RuntimeError("_CHUNK must be a multiple of _NB_LANES")
if _numba is not None:
    from llvmlite import ir as _ir
    from numba.extending import intrinsic as _intrinsic

    @_intrinsic
    def _nb_prefetch(typingctx, array, index):
        """Prefetch for writing the cache line of element ``index`` of the C-contiguous
        ``array`` (llvm.prefetch: a hint, no effect on the values)."""
        def codegen(context, builder, signature, args):
            data = context.make_array(signature.args[0])(context, builder, args[0]).data
            pointer = builder.bitcast(builder.gep(data, [args[1]]), _ir.IntType(8).as_pointer())
            i32 = _ir.IntType(32)
            function = builder.module.declare_intrinsic(
                "llvm.prefetch", [pointer.type], _ir.FunctionType(_ir.VoidType(), [pointer.type, i32, i32, i32]))
            builder.call(function, [pointer, _ir.Constant(i32, 1), _ir.Constant(i32, 3), _ir.Constant(i32, 1)])
            return context.get_dummy_value()

        return _numba.types.none(array, index), codegen




#: |x| up to which _nb_sincos reduces modulo pi/2 itself (its products k * pio2 are exact).
_NB_TRIG_MAX = 1e5


@_jit_plain
def _nb_sincos(x, c, s, n):
    """cos and sin of ``x[:n]`` into ``c`` and ``s``, in a loop LLVM vectorizes: fdlibm's
    reduction modulo pi/2 (k = round(2 x / pi), the three-part Cody-Waite constants of
    e_rem_pio2.c, whose products with k are exact for |x| <= _NB_TRIG_MAX) and its
    kernels on [-pi/4, pi/4] (k_sin.c, k_cos.c), the quadrant by selects: libm's values to
    one ulp of 1 (2.2e-16) in absolute terms.  Larger |x| by libm (np.cos, np.sin)."""
    for l in range(n):
        v = x[l]
        k = np.floor(v * 6.36619772367581382433e-01 + 0.5)
        y = ((v - k * 1.57079632673412561417e+00) - k * 6.07710050630396597660e-11) - k * 2.02226624871116645580e-21
        z = y * y
        sine = y + y * z * (-1.66666666666666324348e-01 + z * (8.33333333332248946124e-03 + z * (
            -1.98412698298579493134e-04 + z * (2.75573137070700676789e-06 + z * (
                -2.50507602534068634195e-08 + z * 1.58969099521155010221e-10)))))
        cosine = 1.0 - 0.5 * z + z * z * (4.16666666666666019037e-02 + z * (-1.38888888888741095749e-03 + z * (
            2.48015872894767294178e-05 + z * (-2.75573143513906633035e-07 + z * (
                2.08757232129817482790e-09 + z * -1.13596475577881948265e-11)))))
        quadrant = k - 4.0 * np.floor(k * 0.25)
        odd = quadrant == 1.0 or quadrant == 3.0
        sv = cosine if odd else sine
        cv = sine if odd else cosine
        s[l] = -sv if quadrant >= 2.0 else sv
        c[l] = -cv if (quadrant == 1.0 or quadrant == 2.0) else cv
    for l in range(n):
        if not abs(x[l]) <= _NB_TRIG_MAX:
            c[l] = np.cos(x[l])
            s[l] = np.sin(x[l])
    return 0


@_jit_plain
def _nb_householder(a, diagonal, beta):
    """Householder QR of ``a`` (m, k), in place, as _householder: the reflector j is
    ``I - beta[j] v v^T`` with ``v`` in ``a[j:, j]``, R's diagonal in ``diagonal`` and
    its strict upper triangle in ``a``."""
    m, k = a.shape
    for j in range(k):
        s = 0.0
        for i in range(j, m):
            s += a[i, j] * a[i, j]
        norm = np.sqrt(s)
        x0 = a[j, j]
        d = -np.copysign(norm, x0)
        diagonal[j] = d
        a[j, j] = x0 - d
        size = norm * (norm + abs(x0))  # |v|^2 / 2
        beta[j] = 1.0 / size if size > 0.0 else 0.0
        for c in range(j + 1, k):
            s = 0.0
            for i in range(j, m):
                s += a[i, j] * a[i, c]
            s *= beta[j]
            for i in range(j, m):
                a[i, c] -= s * a[i, j]
    return 0


@_jit_plain
def _nb_reflect(a, j, beta, target):
    """Apply the reflector j of _nb_householder's ``a`` to the rows j.. of ``target``."""
    m = a.shape[0]
    for c in range(target.shape[1]):
        s = 0.0
        for i in range(j, m):
            s += a[i, j] * target[i, c]
        s *= beta
        for i in range(j, m):
            target[i, c] -= s * a[i, j]
    return 0


@_jit_plain
def _nb_complement(passive, a, diagonal, beta, basis):
    """_complement of one configuration: the orthonormal basis (6, 6 - k) of the
    complement of the passive twists (6, k) into ``basis`` (``a`` scratch (6, k));
    True when the limb is singular (min |R_jj| <= _LIMB_RCOND max |R_jj|)."""
    k = passive.shape[1]
    for i in range(6):
        for j in range(k):
            a[i, j] = passive[i, j]
    _nb_householder(a, diagonal, beta)
    for i in range(6):
        for c in range(6 - k):
            basis[i, c] = 1.0 if i == k + c else 0.0
    for j in range(k - 1, -1, -1):
        _nb_reflect(a, j, beta[j], basis)
    smallest, largest = abs(diagonal[0]), abs(diagonal[0])
    for j in range(1, k):
        smallest = min(smallest, abs(diagonal[j]))
        largest = max(largest, abs(diagonal[j]))
    return smallest <= _LIMB_RCOND * largest


@_jit_inline
def _nb_s_centre(passive, k, free, l):
    """The part of _nb_s_complement common to free = 1 and 2, for lane ``l``: the centre
    r, the velocity u there of the first free joint, |u|, 1 + |r| and whether the limb
    is singular so far."""
    va0, va1, va2 = passive[(0 * k + free) * _NB_LANES + l], passive[(1 * k + free) * _NB_LANES + l], passive[(2 * k + free) * _NB_LANES + l]
    wa0, wa1, wa2 = passive[(3 * k + free) * _NB_LANES + l], passive[(4 * k + free) * _NB_LANES + l], passive[(5 * k + free) * _NB_LANES + l]
    vb0, vb1, vb2 = passive[(0 * k + free + 1) * _NB_LANES + l], passive[(1 * k + free + 1) * _NB_LANES + l], passive[(2 * k + free + 1) * _NB_LANES + l]
    wb0, wb1, wb2 = passive[(3 * k + free + 1) * _NB_LANES + l], passive[(4 * k + free + 1) * _NB_LANES + l], passive[(5 * k + free + 1) * _NB_LANES + l]
    waa = wa0 * wa0 + wa1 * wa1 + wa2 * wa2
    inverse = 1.0 / waa
    p0, p1, p2 = (wa1 * va2 - wa2 * va1) * inverse, (wa2 * va0 - wa0 * va2) * inverse, (wa0 * va1 - wa1 * va0) * inverse
    ab0, ab1, ab2 = wa1 * wb2 - wa2 * wb1, wa2 * wb0 - wa0 * wb2, wa0 * wb1 - wa1 * wb0
    abab = ab0 * ab0 + ab1 * ab1 + ab2 * ab2
    d0, d1, d2 = vb0 - (p1 * wb2 - p2 * wb1), vb1 - (p2 * wb0 - p0 * wb2), vb2 - (p0 * wb1 - p1 * wb0)
    t = (ab0 * d0 + ab1 * d1 + ab2 * d2) / abab
    r0, r1, r2 = p0 + t * wa0, p1 + t * wa1, p2 + t * wa2
    bad = abab <= _LIMB_RCOND ** 2 * waa * (wb0 * wb0 + wb1 * wb1 + wb2 * wb2)
    reach = 1.0 + np.sqrt(r0 * r0 + r1 * r1 + r2 * r2)
    # u_j: the velocity at the centre of the free joint j
    w0, w1, w2 = passive[(3 * k) * _NB_LANES + l], passive[(4 * k) * _NB_LANES + l], passive[(5 * k) * _NB_LANES + l]
    u0 = passive[(0 * k) * _NB_LANES + l] + (w1 * r2 - w2 * r1)
    u1 = passive[(1 * k) * _NB_LANES + l] + (w2 * r0 - w0 * r2)
    u2 = passive[(2 * k) * _NB_LANES + l] + (w0 * r1 - w1 * r0)
    size = np.sqrt(u0 * u0 + u1 * u1 + u2 * u2)
    bad = bad | (size <= _LIMB_RCOND * reach)
    return r0, r1, r2, u0, u1, u2, size, reach, bad


@_jit_plain
def _nb_s_complement(passive, free, basis, singular, n):
    """_s_complement for the lanes ``l < n`` (lane-major, as the kernels; its comments
    there): the closed-form orthonormal basis (6, 3 - free) of the complement of the
    passive twists (6, free + 3) of a limb ending in an S, whose first ``free`` (1 or 2)
    passive joints place its centre, into ``basis``; ``singular[l]`` 1 when the limb is
    singular (the thresholds of _s_complement), else 0.  _nb_s_lanes with ``free`` a
    constant: the offsets into the arrays are then constants plus the lane, which LLVM
    needs to vectorize the loop over the lanes."""
    if free == 2:
        _nb_s_lanes(passive, 2, basis, singular, n)
    else:
        _nb_s_lanes(passive, 1, basis, singular, n)
    return 0


@_jit_inline
def _nb_s_lanes(passive, free, basis, singular, n):
    """The loop of _nb_s_complement (inlined there with ``free`` constant): branch-free
    per lane."""
    k = free + 3
    m = 3 - free
    if free == 2:
        for l in range(n):
            r0, r1, r2, u0, u1, u2, size, reach, bad = _nb_s_centre(passive, k, free, l)
            w0, w1, w2 = passive[(3 * k + 1) * _NB_LANES + l], passive[(4 * k + 1) * _NB_LANES + l], passive[(5 * k + 1) * _NB_LANES + l]
            s0 = passive[(0 * k + 1) * _NB_LANES + l] + (w1 * r2 - w2 * r1)
            s1 = passive[(1 * k + 1) * _NB_LANES + l] + (w2 * r0 - w0 * r2)
            s2 = passive[(2 * k + 1) * _NB_LANES + l] + (w0 * r1 - w1 * r0)
            second = np.sqrt(s0 * s0 + s1 * s1 + s2 * s2)
            bad = bad | (second <= _LIMB_RCOND * reach)
            f0, f1, f2 = u1 * s2 - u2 * s1, u2 * s0 - u0 * s2, u0 * s1 - u1 * s0
            bad = bad | (np.sqrt(f0 * f0 + f1 * f1 + f2 * f2) <= _LIMB_RCOND * size * second)
            # the force (f; r x f), normalized
            c0, c1, c2 = f0, f1, f2
            c3, c4, c5 = r1 * f2 - r2 * f1, r2 * f0 - r0 * f2, r0 * f1 - r1 * f0
            h = 1.0 / np.sqrt(c0 * c0 + c1 * c1 + c2 * c2 + c3 * c3 + c4 * c4 + c5 * c5)
            basis[(0 * m) * _NB_LANES + l] = c0 * h
            basis[(1 * m) * _NB_LANES + l] = c1 * h
            basis[(2 * m) * _NB_LANES + l] = c2 * h
            basis[(3 * m) * _NB_LANES + l] = c3 * h
            basis[(4 * m) * _NB_LANES + l] = c4 * h
            basis[(5 * m) * _NB_LANES + l] = c5 * h
            singular[l] = 1.0 if bad else 0.0
    else:
        for l in range(n):
            r0, r1, r2, u0, u1, u2, size, reach, bad = _nb_s_centre(passive, k, free, l)
            inverse = 1.0 / size
            n0, n1, n2 = u0 * inverse, u1 * inverse, u2 * inverse
            # the helper axis e_h: the first smallest |component| (np.argmin)
            a0, a1, a2 = abs(n0), abs(n1), abs(n2)
            first = (a0 <= a1) & (a0 <= a2)
            second = (not first) & (a1 <= a2)
            f0 = 0.0 if first else (-n2 if second else n1)
            f1 = n2 if first else (0.0 if second else -n0)
            f2 = -n1 if first else (n0 if second else 0.0)
            h = 1.0 / np.sqrt(f0 * f0 + f1 * f1 + f2 * f2)
            f0, f1, f2 = f0 * h, f1 * h, f2 * h
            g0, g1, g2 = n1 * f2 - n2 * f1, n2 * f0 - n0 * f2, n0 * f1 - n1 * f0
            # column 0: (f; r x f), normalized
            c0, c1, c2 = f0, f1, f2
            c3, c4, c5 = r1 * f2 - r2 * f1, r2 * f0 - r0 * f2, r0 * f1 - r1 * f0
            h = 1.0 / np.sqrt(c0 * c0 + c1 * c1 + c2 * c2 + c3 * c3 + c4 * c4 + c5 * c5)
            c0, c1, c2, c3, c4, c5 = c0 * h, c1 * h, c2 * h, c3 * h, c4 * h, c5 * h
            # column 1: (g; r x g), orthogonalized against column 0, normalized
            e0, e1, e2 = g0, g1, g2
            e3, e4, e5 = r1 * g2 - r2 * g1, r2 * g0 - r0 * g2, r0 * g1 - r1 * g0
            dot = c0 * e0 + c1 * e1 + c2 * e2 + c3 * e3 + c4 * e4 + c5 * e5
            e0, e1, e2, e3, e4, e5 = e0 - dot * c0, e1 - dot * c1, e2 - dot * c2, e3 - dot * c3, e4 - dot * c4, e5 - dot * c5
            h = 1.0 / np.sqrt(e0 * e0 + e1 * e1 + e2 * e2 + e3 * e3 + e4 * e4 + e5 * e5)
            basis[(0 * m) * _NB_LANES + l], basis[(0 * m + 1) * _NB_LANES + l] = c0, e0 * h
            basis[(1 * m) * _NB_LANES + l], basis[(1 * m + 1) * _NB_LANES + l] = c1, e1 * h
            basis[(2 * m) * _NB_LANES + l], basis[(2 * m + 1) * _NB_LANES + l] = c2, e2 * h
            basis[(3 * m) * _NB_LANES + l], basis[(3 * m + 1) * _NB_LANES + l] = c3, e3 * h
            basis[(4 * m) * _NB_LANES + l], basis[(4 * m + 1) * _NB_LANES + l] = c4, e4 * h
            basis[(5 * m) * _NB_LANES + l], basis[(5 * m + 1) * _NB_LANES + l] = c5, e5 * h
            singular[l] = 1.0 if bad else 0.0




def _nb_uncached(error):
    """Drop numba's cache after ``error`` loading it: recompile every function uncached,
    with the options it was compiled with (error model, inlining, fastmath)."""
    global _NB_CACHE
    _NB_CACHE = False
    warnings.warn(f"numba could not load its cache of this module ({type(error).__name__}: {error}); "
                  f"compiling without the cache", RuntimeWarning, stacklevel=3)
    for name in _NB_FUNCTIONS:
        function = globals()[name]
        options = {k: v for k, v in function.targetoptions.items() if k != "nopython"}
        globals()[name] = _numba.njit(**options)(function.py_func)



def _nb_call(name, *arguments):
    """The compiled function ``name`` on ``arguments``.  The compiled code raises nothing
    itself: an exception is numba failing to compile or to load its cache; where the
    cache was in use, everything is compiled again uncached (_nb_uncached) and called."""
    try:
        return globals()[name](*arguments)
    except Exception as error:
        if not _NB_CACHE:
            raise
        _nb_uncached(error)
        return globals()[name](*arguments)



def _numba_identification_matrix(joints, out=None):
    """identification_matrix on the numba backend (same arguments, result and errors)."""
    q = _joint_batch(joints)
    shape = (q.shape[0], 6, len(PARAMETERS))
    if out is None:
        out = np.empty(shape)
    elif not isinstance(out, np.ndarray) or out.shape != shape or out.dtype != np.float64 or not out.flags.writeable:
        raise ValueError(f"out: expected a writeable float64 array of shape {shape}, got "
                         f"{getattr(out, 'shape', type(out).__name__)} {getattr(out, 'dtype', '')}".rstrip())
    # one signature (C-contiguous arrays): another layout of ``out`` goes through a C array
    # (numba would compile the loop again for it)
    target = out if out.flags.c_contiguous else np.empty(shape)
    status = np.zeros((_CHUNK, len(_LIMB_KEYS) + 1), dtype=np.uint8)
    arguments = (np.ascontiguousarray(q), _NB_VALUES, _NB_ROTATIONS, _NB_FREE, target, status)
    stop = _nb_call("_nb_identification", *arguments)
    if status.any():
        raise _nb_failure(stop, status)
    if target is not out:
        out[...] = target
    return out
