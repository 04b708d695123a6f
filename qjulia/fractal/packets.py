"""Packet kernels: the hot orbit loops run across W rays (or points) at once, for SIMD.

The scalar kernels of :mod:`qjulia.fractal.kernels` and
:mod:`qjulia.fractal.grid_kernels` (the readable reference, ``backend="scalar"``)
trace one ray per task: each Julia iteration waits for the previous one, a
latency-bound chain, and the vector units idle. Here each task keeps W *lanes*
busy (persistent lanes):

* all lane state lives in one flat float64 buffer ``f`` of NF * W values, field
  ``F`` of lane ``l`` at ``F * W + l``; W, K and the fields are compile-time
  constants, so every lane loop has a constant trip count and constant offsets;
* a *pass* (:func:`_make_passes`) runs K Julia iterations (K_MARCH in the marching
  kernels) on every lane in registers; a lane whose orbit is done (escaped, out of
  iterations, derivative overflow) is frozen by selects (``x = new if active else x``),
  which LLVM turns into masked vector operations, on what is read after the orbit (its
  count, |q|^2, |q'|^2, trap): its q goes on unselected until the next orbit start;
* once at least THRESH (THRESH_MARCH) lanes are done, a branch-free *fix-up* computes the DE of
  every lane (with :func:`plog`, an inlined polynomial log: libm's does not
  vectorise) in one loop, then in a second the per-ray decision (hit, miss, step,
  occlusion) and the next point, whose orbit the next :func:`_make_start` restarts;
* a lane whose job ended is refilled from its task's queue by scalar code, and
  its orbit started by a vector loop (:func:`_make_start`). Rays (primary, shadow) and
  seed lines have a branchy handler (ends are rare: tens of DE per ray; the line
  logic is a state machine); point jobs (DE/trap values, potentials) refill
  branch-free, lane l taking the task's jobs l, l + W, ... (:func:`_refill_points`).
  The refills are scalar because LLVM does not emit gathers for this CPU (they
  are slow on it): a vector refill compiles to scalar code anyway;
* a kernel runs one *task* of interleaved segments of the input (SEG rays of an
  image row; :func:`task_layout`), without the GIL (``nogil``); :func:`_run` hands the
  tasks to numba's thread count of Python threads, each taking the next task when it is
  done, so every thread gets an even share of the image. (numba's ``prange`` did the
  same, but its parallel-loop lowering cost a third to a half of each kernel's compile.) The
  threads are a pool that lives as long as the process (:class:`_Pool`): a call wakes them.

Results equal the scalar kernels' up to rounding (FMA contraction and the
polynomial log move a DE by about an ulp): tests assert the same hit mask,
identical step and iteration counts and depth within 1e-12 relative on the
benchmark scene, and the same mesh samples bit for bit (grid points are rounded
as the scalar kernel rounds them, :func:`_grid_point`).

Inlining: numba's own inlining (``inline="always"``, in numba IR, before typing) is kept
for small per-lane helpers of the vector loops (the lane DE, the orbit-done test, the
select-form deferral, the shadow fix-up, the point kernels' refill and DE fix-up); the
per-task helpers, the fix-up's DE loop (:func:`_lane_des`) and the ray fix-up are ordinary
functions, which LLVM inlines or calls (measured beside the all-inlined
build: the trace kernel compiled in 15.5 instead of 25 CPU-s, the shadow kernel in 15.4
instead of 20, with the same images and no slower renders). The shared vector loops, the passes
(:func:`_make_passes`, :func:`_make_surface_passes`) and the orbit start
(:func:`_make_start`), are ordinary functions too, built once per flag set by factories
(so their flags stay compile-time constants) and called by every kernel: numba types and
compiles each once per process (the first render's trace, shadow and mesh kernels share
them) and links its code into each caller. Inlined in numba IR, each kernel typed them
again, and numba's inlining pass itself cost seconds for the big surface pass (measured with
the pipeline times numba records: 5.5 s of the normals kernel's wall time, loaded); a
literal ``idle = 0`` argument would compile a second signature, hence ``np.int64(idle)``.
Measured with ``tools/bench_compile.py --commands`` on a fresh cache, back to back with the
build that inlined them (loaded host, load 5-6, two runs): the first render took 15.6 instead
of 27.4 and 15.6 instead of 23.2 CPU-s (warm 0.7-1.1); a review's runs of the first render
alone, back to back at load 2-3, found +14.7 to +16.0 against +17.4 to +20.9 CPU-s over warm
(so the saving is 3-12 CPU-s, by load); ``--mesh`` (the first mesh, no render
before it) 19.2 instead of 24.0 and 21.6 instead of 24.8 CPU-s over warm; the same images, kernel outputs and meshes
bit for bit, and renders no slower (paired whole renders, new/old CPU-s: 0.95x at 1024^2,
1.01x with soft shadows at 512^2).

Compilation: ``error_model='numpy'`` (no zero-division branches),
``boundscheck=False``, and fastmath limited to ``{'contract'}`` (FMA): full
fastmath assumes no NaN/inf and may fold away the rule that a non-finite DE is
a hit (inside). The shared vector loops and the surface kernel are built by factories
whose flag q3 numba treats as a constant (False: q3 stays exactly 0, as when c3 = 0 and the
slice has no 4th component); only the general build (q3 = True) is compiled: a 3D-only variant
traced 6-9 % faster on the benchmark render but was a second compile of every
kernel (tens of CPU-seconds) for the first scene with a 4th component, so one
cached set now serves every scene (``tools/bench_compile.py``). Vector width: LLVM prefers 256-bit vectors on AVX-512
Intel CPUs unless ``NUMBA_CPU_FEATURES`` says otherwise (see
:mod:`qjulia.fractal.simd`). The first use of a kernel in a process loads it
from numba's cache or compiles it (seconds each, once; ``tools/bench_compile.py``):
:func:`ensure_compiled`, which announces a compile on the ``qjulia.compile``
logger.

Parameters are packed as in :mod:`qjulia.fractal.params`; every public kernel
here has the arguments and outputs of its scalar counterpart, but one: the renderer's
pass at the hits (:func:`hit_surface`, the "normals" kernel, which also serves
:func:`normals_analytic`) runs the Jacobian orbit of the analytic normal and the DE orbit of
:func:`de_points` side by side from each hit point (each in its own vector loop: one loop of
both did not vectorise), so a render gets normals, escape counts and orbit traps from one
kernel call and no points kernel (measured on the benchmark render, 1024^2: 0.13 s, as the
normals kernel alone took; the points kernel's call, 0.07-0.2 s on a loaded host, is gone).
The same kernel gives DE values alone (:func:`surface_values`: its Jacobian loop skipped, a
uniform branch): the renderer's ao "de" samples, so a render compiles no points kernel.
Kernels of higher layers (the shading kernel of :mod:`qjulia.rendering.kernels`) load
through :func:`ensure_compiled` too (:func:`register_kernel`).
"""
from __future__ import annotations

import itertools
import logging
import math
import os
import queue
import threading
import time

import numpy as np
from llvmlite import ir
from numba import config as _numba_config
from numba import get_num_threads as _numba_num_threads
from numba import njit
from numba.np.ufunc import parallel as _numba_parallel
from numba.core import types
from numba.extending import intrinsic

from ..io.progress import Reporter, compile_tally, watch_compiles
from .numba_start import target_start
from .params import DR2_LIMIT, EXHAUSTED, HIT, MISS
from .ray_rules import jump_target, sphere_interval

__all__ = ["W", "K", "THRESH", "plog", "task_layout", "get_num_threads", "ensure_compiled", "register_kernel", "KERNELS", "trace_rays",
           "shadow_rays", "hit_shadows", "de_points", "normals_analytic", "hit_surface", "surface_values", "potentials", "eval_subblocks",
           "march_lines"]

#: lanes per packet: 32 float64 = four AVX-512 (eight AVX2) vectors per field
W = 32
#: Julia iterations per pass
K = 2
#: a fix-up runs once at least this many lanes have finished their orbit
THRESH = 24
#: K and THRESH of the marching kernels' pass (primary and shadow rays, the mesher's samples and
#: lines); in every pass of :func:`_make_passes` (these and the point kernels': de_points,
#: potentials, central normals) a done lane's q goes on unselected: three iterations a pass and
#: 28 lanes done before a fix-up. Measured on this AVX2 host (loaded, one thread, the benchmark
#: scene at 512^2, min over 3 interleaved runs, CPU-s): primary rays 0.350 s with K, THRESH and
#: the selects, 0.219 s so (K 2 / THRESH 28: 0.234; 3 / 30: 0.287; 4 / 28: 0.293; 3 / 26: 0.253),
#: soft shadow rays 0.117 -> 0.082 s; the same results bit for bit
K_MARCH = 3
THRESH_MARCH = 28

_OPTS = dict(cache=True, error_model="numpy", boundscheck=False, fastmath={"contract"})
#: the same without contraction: for kernels whose numpy twin must agree to the last bits it can
#: (an FMA rounds once where numpy rounds twice)
_OPTS_STRICT = dict(cache=True, error_model="numpy", boundscheck=False)

# ---------------------------------------------------------------------------
# the polynomial log: fdlibm's e_log.c without its branches


@intrinsic
def _f2i(typingctx, x):
    """The bits of a float64 as int64 (a bitcast; vectorises)."""
    def codegen(context, builder, sig, args):
        return builder.bitcast(args[0], ir.IntType(64))
    return types.int64(types.float64), codegen


@intrinsic
def _i2f(typingctx, x):
    """The float64 with the bits of an int64."""
    def codegen(context, builder, sig, args):
        return builder.bitcast(args[0], ir.DoubleType())
    return types.float64(types.int64), codegen


@intrinsic
def _opaque(typingctx, x):
    """x unchanged, through an empty inline asm that LLVM cannot look into: an operation on the
    result is never fused with the one that made x (the FMA contraction that fastmath
    {'contract'} allows everywhere in a kernel, helpers inlined into it included). Its bits
    pass through an integer register (the constraint "r" exists on every target)."""
    def codegen(context, builder, sig, args):
        i64 = ir.IntType(64)
        bits = builder.asm(ir.FunctionType(i64, [i64]), "", "=r,0", [builder.bitcast(args[0], i64)], False, "")
        return builder.bitcast(bits, ir.DoubleType())
    return types.float64(types.float64), codegen


#: 1.5 * 2^52 and its bits: for an integer k with |k| < 2^51 the float64 with the bits
#: _MAGIC_BITS + k is _MAGIC + k (its unit in the last place is 1), so both conversions below are exact
_MAGIC = 6755399441055744.0
_MAGIC_BITS = 0x4338000000000000


@njit(inline="always", **_OPTS)
def _small_i2f(k):
    """float(k) of an int64 |k| < 2^51, exactly, in integer and float operations that vectorise:
    without AVX-512DQ (AVX2 hosts) LLVM has no vector int64 -> float64 conversion and
    scalarises ``float(k)``, four extracts and conversions per vector (the DE fix-up's log)."""
    return _i2f(k + _MAGIC_BITS) - _MAGIC


@njit(inline="always", **_OPTS)
def _small_f2i(v):
    """np.int64(v) of an integer-valued float64 |v| < 2^51, exactly (:func:`_small_i2f`'s inverse,
    vectorising where ``np.int64(v)`` is scalarised)."""
    return _f2i(v + _MAGIC) - _MAGIC_BITS


_LN2_HI = 6.93147180369123816490e-01
_LN2_LO = 1.90821492927058770002e-10
_LG1 = 6.666666666666735130e-01
_LG2 = 3.999999999940941908e-01
_LG3 = 2.857142874366239149e-01
_LG4 = 2.222219843214978396e-01
_LG5 = 1.818357216161805012e-01
_LG6 = 1.531383769920937332e-01
_LG7 = 1.479819860511658591e-01
_TWO54 = 18014398509481984.0


@njit(inline="always", **_OPTS)
def plog(x):
    """Natural log of a positive finite float64 within about 1 ulp, without branches.

    x = 2^k m with m in [sqrt(2)/2, sqrt(2)), f = m - 1, s = f / (2 + f), and
    log(1 + f) = f - f^2/2 + s (f^2/2 + R(s^2)) with fdlibm's minimax R.
    Subnormal x is scaled by 2^54 first. 0, inf, NaN and negative x give a
    meaningless value that callers select away.
    """
    sub = x < 2.2250738585072014e-308
    x = x * _TWO54 if sub else x
    bits = _f2i(x)
    hx = bits >> 32
    k = (hx >> 20) - 1023
    hx &= 0x000FFFFF
    i = (hx + 0x95F64) & 0x100000
    k += i >> 20
    k = k - 54 if sub else k
    m = _i2f(((hx | (i ^ 0x3FF00000)) << 32) | (bits & 0xFFFFFFFF))
    f = m - 1.0
    s = f / (2.0 + f)
    dk = _small_i2f(k)   # float(k), vectorising on AVX2
    z = s * s
    w = z * z
    t1 = w * (_LG2 + w * (_LG4 + w * _LG6))
    t2 = z * (_LG1 + w * (_LG3 + w * (_LG5 + w * _LG7)))
    r = t2 + t1
    hfsq = 0.5 * f * f
    return dk * _LN2_HI - ((hfsq - (s * (hfsq + r) + dk * _LN2_LO)) - f)


# ---------------------------------------------------------------------------
# lane buffer: field F of lane l at F * W + l (float64; counts are exact integers)

_Q0, _Q1, _Q2, _Q3, _A, _B, _R2, _DR2, _N, _TRAP, _PX = 0, 1, 2, 3, 4, 5, 6, 7, 8, 9, 10  # orbit
_ID, _END, _DE = 11, 12, 13       # job id (-1: idle), needs the scalar handler, last DE
_X, _Y, _Z = 14, 15, 16           # ray direction or job point
_T, _T1, _TP, _LO, _MODE, _STEPS, _ITERS, _RES = 17, 18, 19, 20, 21, 22, 23, 24
_J = 25                           # 12 fields: the Jacobian of the analytic normal
_GO, _SX, _SY, _SZ = 37, 38, 39, 40   # start an orbit at (SX, SY, SZ) in the next vector start
_CNTL = 41                        # jobs a lane took (point kernels: lane l takes jobs l, l + W, ...)
# the surface kernel's second orbit (the DE orbit of de_points, beside the Jacobian's in Q0..Q3, R2, N)
_EQ0, _EQ1, _EQ2, _EQ3, _EA, _EB, _ER2, _EDR2, _EN, _ETRAP = 42, 43, 44, 45, 46, 47, 48, 49, 50, 51
_NF = 52


#: jobs per segment: consecutive rays (part of an image row) or points go to one task
SEG = 64
#: seed lines per segment (a line is a long job)
LSEG = 4
#: sub-blocks per segment (neighbours share cache lines of their block's samples)
SSEG = 16


class _Pool:
    """Worker threads that stay for the life of the process (daemons, started on first need),
    so a kernel call wakes its helpers instead of starting threads (a thread start cost ~7 ms
    a call on a loaded host, and a render makes a dozen calls). A job is handed to a helper
    through one queue; the caller runs tasks too and waits for its helpers (one semaphore
    release each). Several callers may share the pool: each also runs its own tasks, so each
    job ends even if its helpers come late. A forked child starts with no workers."""

    def __init__(self):
        self.lock = threading.Lock()
        self._reset()

    def _reset(self):
        self.jobs = queue.SimpleQueue()
        self.workers = 0
        self.pid = os.getpid()

    def helpers(self, n: int) -> None:
        """Make sure at least n worker threads are running."""
        with self.lock:
            if self.pid != os.getpid():     # a forked child: the parent's threads are not here
                self._reset()
            while self.workers < n:
                threading.Thread(target=self._serve, daemon=True, name=f"qjulia-kernel-{self.workers}").start()
                self.workers += 1

    def _serve(self):
        while True:
            work, done = self.jobs.get()
            try:
                work()
            finally:
                work = None     # do not hold the finished job's arrays until the next job
                done.release()
                done = None


_POOL = _Pool()


def get_num_threads() -> int:
    """numba's thread count (:func:`numba.get_num_threads`), without launching numba's own
    thread pool, which no kernel here uses (the tasks run on :class:`_Pool`): numba's first
    get_num_threads starts its threading layer (a native library, its threads and an import of
    multiprocessing: 30-100 ms of a render's start). Until that layer is up,
    numba.set_num_threads cannot have been called (it starts the layer), so the count is
    numba's default, ``numba.config.NUMBA_NUM_THREADS``, as numba documents it."""
    if getattr(_numba_parallel, "_is_initialized", True):
        return _numba_num_threads()
    return int(_numba_config.NUMBA_NUM_THREADS)


def _run(kernel, ntasks: int, *args, progress=None) -> None:
    """kernel(tk, *args) for every task tk in range(ntasks), on min(numba's thread count,
    ntasks) threads (this one and helpers of a pool that lives as long as the process), each
    taking the next task as it finishes one. An exception in a task, or KeyboardInterrupt in
    this thread (raised between two of its tasks), stops the handing out of tasks; the tasks
    already running finish, then it is raised here. progress(done, ntasks): called in this
    thread after each task it ran, done the tasks finished by all threads."""
    nth = min(get_num_threads(), int(ntasks))
    finished = itertools.count(1)
    if nth <= 1:
        for tk in range(ntasks):
            kernel(tk, *args)
            if progress is not None:
                progress(tk + 1, ntasks)
        return
    nxt = itertools.count()
    stop = threading.Event()
    errors: list = []
    me = threading.get_ident()

    def work():
        try:
            while not stop.is_set():
                tk = next(nxt)          # atomic under the GIL
                if tk >= ntasks:
                    return
                kernel(tk, *args)
                done = next(finished)
                if progress is not None and threading.get_ident() == me:
                    progress(done, ntasks)
        except BaseException as e:      # re-raised in the calling thread below
            errors.append(e)
            stop.set()

    _POOL.helpers(nth - 1)
    done = threading.Semaphore(0)
    for _ in range(nth - 1):
        _POOL.jobs.put((work, done))
    waited = 0
    try:
        work()
        while waited < nth - 1:
            done.acquire()
            waited += 1
    except BaseException:               # KeyboardInterrupt during the wait
        stop.set()
        while waited < nth - 1:
            done.acquire()
            waited += 1
        raise
    if errors:
        raise errors[0]


def task_layout(m: int, seg: int = SEG, per_thread: int = 4) -> int:
    """Tasks for m jobs: segments of seg consecutive jobs dealt round-robin to per_thread
    tasks per thread (so each thread gets an even spread of the image), at most one task
    per segment."""
    nseg = -(-m // seg)
    return max(1, min(nseg, per_thread * get_num_threads()))


@njit(**_OPTS)
def _job(task, pos, seg, ntasks):
    """Index of the pos-th job of a task: segments task, task + ntasks, ... of length seg."""
    s = pos // seg
    return (task + s * ntasks) * seg + (pos - s * seg)


@njit(**_OPTS)
def _task_size(task, m, seg, ntasks):
    """Number of jobs of a task (the last segment of the input may be short)."""
    nseg = (m + seg - 1) // seg
    if task >= nseg:
        return 0
    full = (nseg - task + ntasks - 1) // ntasks
    size = full * seg
    if (nseg - 1 - task) % ntasks == 0:
        size -= nseg * seg - m
    return size


@njit(**_OPTS)
def _lanes(P):
    """A fresh lane buffer: every lane idle and due for the scalar handler."""
    f = np.zeros(_NF * W)
    for l in range(W):
        f[_ID * W + l] = -1.0
        f[_N * W + l] = P[20]
        f[_END * W + l] = 1.0
    return f


@njit(**_OPTS)
def _defer_start(f, l, x, y, z):
    """Have lane l's orbit start at (x, y, z) in the next :func:`_make_start` (vector code)."""
    f[_SX * W + l] = x
    f[_SY * W + l] = y
    f[_SZ * W + l] = z
    f[_GO * W + l] = 1.0


@njit(inline="always", **_OPTS)
def _orbit_done(f, l, maxit, bail2, deriv):
    """Whether lane l's orbit is done (idle lanes included: their N is maxit)."""
    if deriv:
        return not ((f[_N * W + l] < maxit) & (f[_R2 * W + l] <= bail2) & (f[_DR2 * W + l] <= DR2_LIMIT))
    return not ((f[_N * W + l] < maxit) & (f[_R2 * W + l] <= bail2))


@njit(inline="always", **_OPTS)
def _defer_where(f, l, go, x, y, z):
    """:func:`_defer_start` of lane l where go, in select form (vector loops), where every GO
    is 0 (after the :func:`_make_start` that cleared them: a fix-up, a point kernel's refill): the
    orbits of the lanes with go restart at (x, y, z) in the next :func:`_make_start`, together
    with those the scalar handler starts (one restart loop per fix-up instead of two). GO is
    stored, not selected: a select of its old value compiled to a gather and a scatter."""
    sx = f[_SX * W + l]
    sy = f[_SY * W + l]
    sz = f[_SZ * W + l]
    f[_SX * W + l] = x if go else sx
    f[_SY * W + l] = y if go else sy
    f[_SZ * W + l] = z if go else sz
    f[_GO * W + l] = 1.0 if go else 0.0


@njit(inline="always", **_OPTS)
def _refill_points(f, pts, size, tk, ntasks, maxit, bail2, deriv):
    """Refill of the point kernels, scalar but branch-free (no gathers, which LLVM does
    not emit for CPUs where they are slow, and no mispredicted branches): each lane
    whose orbit is done takes its next job, the task's jobs l, l + W, l + 2W, ... (no
    prefix sum), loads its point into SX..SZ and sets GO; a lane with no job left goes
    idle (ID -1, orbit done). Returns the number of idle lanes."""
    idle = 0
    for l in range(W):
        e = _orbit_done(f, l, maxit, bail2, deriv)
        c = f[_CNTL * W + l]
        p = l + W * int(c)
        more = p < size
        take = e & more
        j = _job(tk, p, SEG, ntasks)
        jl = j if take else 0
        x = pts[jl, 0]
        y = pts[jl, 1]
        z = pts[jl, 2]
        old = f[_ID * W + l]
        n = f[_N * W + l]
        _defer_where(f, l, take, x, y, z)
        nid = float(j) if take else -1.0
        nid = nid if e else old
        f[_ID * W + l] = nid
        f[_CNTL * W + l] = c + 1.0 if take else c
        f[_N * W + l] = maxit if e & (not more) else n
        idle += 1 if nid < 0.0 else 0
    return idle


@njit(inline="always", **_OPTS)
def _pow2m(n):
    """2^-n exactly for an integer-valued float n >= 0 (0.5 ** n), without pow."""
    k = int(n)
    e = 1023 - k
    sh = min(max(1074 - k, 0), 62)
    normal = _i2f(max(e, 1) << 52)
    sub = _i2f(np.int64(1) << sh)
    return normal if e >= 1 else (sub if k <= 1074 else 0.0)


@njit(**_OPTS)
def _frame(P):
    """The slice frame P[4:20] as a tuple of scalars, loaded once before a lane loop
    (loads inside a predicated loop body become gathers)."""
    return (P[4], P[5], P[6], P[7], P[8], P[9], P[10], P[11], P[12], P[13], P[14], P[15],
            P[16], P[17], P[18], P[19])


def _general(make):
    """What make(q3=True) builds (the shared loops, the surface kernel): the 4D orbit, right for every c and slice (see the
    module docs for why there is no 3D-only build)."""
    return make(True)


def _make_passes(q3, trap, deriv, k=K, thresh=THRESH):
    """passes(f, P, idle): passes of k Julia iterations on every lane until a fix-up is
    due: thresh lanes' orbits done, at least one of them busy (idle: the idle lanes).

    The operations and their order are the scalar ``_orbit``'s (deriv=True) or
    ``potential_point``'s (deriv=False: no derivative and no overflow stop); a
    lane's orbit is frozen by selects once it escaped, ran out of iterations or
    (deriv) its derivative overflowed: its count N, |q|^2 (R2), |q'|^2 (DR2) and trap, the
    values its DE, its done test and the kernels read. Its q (Q0..Q3, A, B) goes on
    unselected once the orbit is done (to inf or NaN for an escaped orbit: nothing reads it
    before the next orbit start overwrites it), six selects fewer per iteration and fewer
    values live in registers (measured with K_MARCH and THRESH_MARCH: see there). trap: keep
    the minimum |q|^2.

    An ordinary function (not inlined in numba IR), built once per flag set: numba types and
    compiles it once per process for every kernel that calls it (see "Inlining:" in the
    module docs). Call it with a non-literal idle (``np.int64(idle)``): a literal 0 is typed
    as its own signature, a second compile.
    """
    @njit(**_OPTS)
    def passes(f, P, idle):
        c0 = P[0]
        c1 = P[1]
        c2 = P[2]
        c3 = P[3]
        maxit = P[20]
        bail2 = P[21]
        while True:
            nd = 0
            for l in range(W):
                q0 = f[_Q0 * W + l]
                q1 = f[_Q1 * W + l]
                q2 = f[_Q2 * W + l]
                q3v = f[_Q3 * W + l]
                a = f[_A * W + l]
                b = f[_B * W + l]
                r2 = f[_R2 * W + l]
                dr2 = f[_DR2 * W + l]
                n = f[_N * W + l]
                tr = f[_TRAP * W + l]
                for _ in range(k):
                    if deriv:
                        act = (n < maxit) & (r2 <= bail2) & (dr2 <= DR2_LIMIT)
                        d2 = 4.0 * r2 * dr2
                        dr2 = d2 if act else dr2
                    else:
                        act = (n < maxit) & (r2 <= bail2)
                    t = 2.0 * q0
                    n0 = (a + c0) - b
                    n1 = t * q1 + c1
                    n2 = t * q2 + c2
                    na = n0 * n0
                    if q3:
                        n3 = t * q3v + c3
                        nb = n1 * n1 + (n2 * n2 + n3 * n3)
                        q3v = n3
                    else:
                        nb = n1 * n1 + n2 * n2
                    nr = na + nb
                    q0 = n0
                    q1 = n1
                    q2 = n2
                    a = na
                    b = nb
                    r2 = nr if act else r2
                    n = n + 1.0 if act else n
                    if trap:
                        tr = nr if (act & (nr < tr)) else tr
                f[_Q0 * W + l] = q0
                f[_Q1 * W + l] = q1
                f[_Q2 * W + l] = q2
                if q3:
                    f[_Q3 * W + l] = q3v
                f[_A * W + l] = a
                f[_B * W + l] = b
                f[_R2 * W + l] = r2
                f[_N * W + l] = n
                if deriv:
                    f[_DR2 * W + l] = dr2
                    done = not ((n < maxit) & (r2 <= bail2) & (dr2 <= DR2_LIMIT))
                else:
                    done = not ((n < maxit) & (r2 <= bail2))
                if trap:
                    f[_TRAP * W + l] = tr
                nd += 1 if done else 0
            if nd >= thresh and nd > idle:
                return
    return passes


def _make_start(q3):
    """start(f, P): start the orbits the scalar handlers deferred (GO = 1), all lanes at once,
    in select form (a vector loop): lane l's orbit starts at (SX, SY, SZ). An ordinary
    function (built once, as the passes of :func:`_make_passes`)."""
    @njit(**_OPTS)
    def start(f, P):
        fr = _frame(P)
        for l in range(W):
            go = f[_GO * W + l] != 0.0
            x = f[_SX * W + l]
            y = f[_SY * W + l]
            z = f[_SZ * W + l]
            q0 = fr[0] + x * fr[4] + y * fr[8] + z * fr[12]
            q1 = fr[1] + x * fr[5] + y * fr[9] + z * fr[13]
            q2 = fr[2] + x * fr[6] + y * fr[10] + z * fr[14]
            a = q0 * q0
            if q3:
                qq3 = fr[3] + x * fr[7] + y * fr[11] + z * fr[15]
                b = q1 * q1 + (q2 * q2 + qq3 * qq3)
                o3 = f[_Q3 * W + l]
                f[_Q3 * W + l] = qq3 if go else o3
            else:
                b = q1 * q1 + q2 * q2
            o0 = f[_Q0 * W + l]
            o1 = f[_Q1 * W + l]
            o2 = f[_Q2 * W + l]
            oa = f[_A * W + l]
            ob = f[_B * W + l]
            orr = f[_R2 * W + l]
            od = f[_DR2 * W + l]
            on = f[_N * W + l]
            ox = f[_PX * W + l]
            otr = f[_TRAP * W + l]
            f[_Q0 * W + l] = q0 if go else o0
            f[_Q1 * W + l] = q1 if go else o1
            f[_Q2 * W + l] = q2 if go else o2
            f[_A * W + l] = a if go else oa
            f[_B * W + l] = b if go else ob
            f[_R2 * W + l] = a + b if go else orr
            f[_DR2 * W + l] = 1.0 if go else od
            f[_N * W + l] = 0.0 if go else on
            f[_PX * W + l] = x if go else ox
            f[_TRAP * W + l] = a + b if go else otr
            f[_GO * W + l] = 0.0
    return start


#: the general (q3) builds of the shared vector loops, called by every kernel: the start and
#: the passes of the marching kernels (rays, shadow rays, the mesher's grid and lines) and of
#: the point kernels (DE with its trap; potentials)
_START = _general(_make_start)
_PASSES_MARCH = _general(lambda q3: _make_passes(q3, False, True, K_MARCH, THRESH_MARCH))
_PASSES_DE = _general(lambda q3: _make_passes(q3, True, True))
_PASSES_POT = _general(lambda q3: _make_passes(q3, False, False))


@njit(**_OPTS)
def _de_params(P):
    """(max iterations, bailout^2, fault on, fault x_lo, fault x_hi, fault value) from P."""
    return P[20], P[21], P[22] != 0.0, P[23], P[24], math.nan if P[22] == 1.0 else math.inf


@njit(inline="always", **_OPTS)
def _lane_de(f, l, dp):
    """(orbit done, DE) of lane l, branch-free: the scalar kernel's DE, its guards
    (DE 0 where the orbit did not escape or the derivative overflowed; a non-finite
    value is 0) and then the fault injection of P[22:25]; dp is :func:`_de_params`."""
    maxit, bail2 = dp[0], dp[1]
    r2 = f[_R2 * W + l]
    dr2 = f[_DR2 * W + l]
    done = not ((f[_N * W + l] < maxit) & (r2 <= bail2) & (dr2 <= DR2_LIMIT))
    return done, _de_of(r2, dr2, f[_PX * W + l], dp)


@njit(inline="always", **_OPTS)
def _de_of(r2, dr2, px, dp):
    """The DE of a finished orbit (|q|^2 = r2, |q'|^2 = dr2, started at scene x = px) with the
    scalar kernel's guards and fault injection (see :func:`_lane_de`)."""
    maxit, bail2, fault, xlo, xhi, bad = dp
    de = 0.25 * plog(r2) * math.sqrt(r2 / dr2)  # 0.5 |q| ln|q| / |q'|, one sqrt fewer
    esc = (r2 > bail2) & (dr2 <= DR2_LIMIT) & (de < math.inf)
    de = de if esc else 0.0
    inj = fault & (xlo <= px) & (px <= xhi)
    return bad if inj else de


@njit(inline="always", **_OPTS)
def _de_fixup(f, P):
    """Vector fix-up of point jobs: the DE of every lane into DE, END where it is due.
    Returns the number of lanes due for the scalar handler."""
    dp = _de_params(P)
    ne = 0
    for l in range(W):
        done, de = _lane_de(f, l, dp)
        busy = f[_ID * W + l] >= 0.0
        f[_DE * W + l] = de
        e = done & busy
        f[_END * W + l] = 1.0 if e else 0.0
        ne += 1 if e else 0
    return ne


# ---------------------------------------------------------------------------
# primary rays


@njit(**_OPTS)
def _lane_des(f, dp):
    """The DE of every lane (:func:`_lane_de`) into DE, in a vector loop of its own: a
    fix-up's first loop, before its decisions. Apart, the divisions, square roots and logs of
    all lanes overlap; in one loop with the decisions and the orbit restart they waited on
    each other (measured: the primary trace 8-10 % faster; the same results)."""
    for l in range(W):
        f[_DE * W + l] = _lane_de(f, l, dp)[1]


@njit(**_OPTS)
def _ray_fixup(f, P, T, ex, ey, ez):
    """Vector step of every marching lane whose orbit is done (scalar ``trace_ray``):
    hit, miss, exhausted or the next point t + step, where the orbit restarts (GO: in the
    next :func:`_make_start`). Lanes that ended, hit (a bisection may follow) or are bisecting
    get END = 1."""
    eps0 = T[0]
    eps1 = T[1]
    k = T[2]
    cap = T[3]
    max_steps = T[4]
    dp = _de_params(P)
    ne = 0
    _lane_des(f, dp)
    for l in range(W):
        done = _orbit_done(f, l, dp[0], dp[1], True)
        de = f[_DE * W + l]
        busy = f[_ID * W + l] >= 0.0
        t = f[_T * W + l]
        t1 = f[_T1 * W + l]
        tp = f[_TP * W + l]
        bis = f[_MODE * W + l] > 0.0
        steps0 = f[_STEPS * W + l]
        iters0 = f[_ITERS * W + l]
        n = f[_N * W + l]
        fx = done & busy
        steps = steps0 + 1.0
        hit = (not (de > eps0 + eps1 * t)) | (de == math.inf)
        step = k * de
        step = cap if (cap > 0.0) & (step > cap) else step
        tn = t + step
        adv = (not hit) & (not bis)
        miss = adv & (tn > t1)
        exh = adv & (not miss) & (steps >= max_steps)
        end = fx & ((not adv) | miss | exh)
        status = float(EXHAUSTED) if exh else float(HIT)
        f[_RES * W + l] = float(MISS) if miss else status
        t_new = tn if fx & adv else t
        f[_T * W + l] = t_new
        f[_TP * W + l] = t if fx & adv else tp
        f[_STEPS * W + l] = steps if fx else steps0
        f[_ITERS * W + l] = iters0 + n if fx else iters0
        f[_END * W + l] = 1.0 if end else 0.0
        ne += 1 if end else 0
        go = fx & (not end)
        _defer_where(f, l, go, ex + t_new * f[_X * W + l], ey + t_new * f[_Y * W + l], ez + t_new * f[_Z * W + l])
    return ne


def _make_trace():
    @njit(nogil=True, **_OPTS)
    def run(tk, eye, dirs, P, T, ntasks, out_t, out_status, out_steps, out_iters):
        size = _task_size(tk, dirs.shape[0], SEG, ntasks)
        ex = eye[0]
        ey = eye[1]
        ez = eye[2]
        eps0 = T[0]
        eps1 = T[1]
        refine = T[6]
        f = _lanes(P)
        pos = np.int64(0)   # int64 from the start: a literal 0 would type a second _job signature
        ne = 1
        idle = 0
        while True:
            if ne > 0:
                idle = 0
                for l in range(W):
                    if f[_END * W + l] != 0.0:
                        f[_END * W + l] = 0.0
                        if f[_ID * W + l] >= 0.0:
                            # a bisection step, a hit that starts one, or the ray's end
                            t = f[_T * W + l]
                            mode = f[_MODE * W + l]
                            lo = f[_LO * W + l]
                            if mode > 0.0:
                                mid = 0.5 * (lo + t)
                                de = f[_DE * W + l]
                                if de > eps0 + eps1 * mid and de != math.inf:
                                    lo = mid
                                else:
                                    t = mid
                                mode -= 1.0
                            elif f[_RES * W + l] == HIT and refine > 0.0 and f[_TP * W + l] >= 0.0:
                                lo = f[_TP * W + l]
                                mode = refine
                            if mode > 0.0:
                                f[_T * W + l] = t
                                f[_LO * W + l] = lo
                                f[_MODE * W + l] = mode
                                mid = 0.5 * (lo + t)
                                _defer_start(f, l, ex + mid * f[_X * W + l], ey + mid * f[_Y * W + l],
                                             ez + mid * f[_Z * W + l])
                                continue
                            i = int(f[_ID * W + l])
                            st = int(f[_RES * W + l])
                            out_t[i] = math.inf if st == MISS else t
                            out_status[i] = st
                            out_steps[i] = int(f[_STEPS * W + l])
                            out_iters[i] = int(f[_ITERS * W + l])
                        f[_ID * W + l] = -1.0
                        f[_N * W + l] = P[20]
                        while pos < size:
                            i = _job(tk, pos, SEG, ntasks)
                            pos += 1
                            dx = dirs[i, 0]
                            dy = dirs[i, 1]
                            dz = dirs[i, 2]
                            t0, t1 = sphere_interval(ex, ey, ez, dx, dy, dz, T[5])
                            if t0 > t1 or T[4] < 1.0:  # misses the ball / no steps allowed
                                out_t[i] = math.inf if t0 > t1 else t0
                                out_status[i] = MISS if t0 > t1 else EXHAUSTED
                                out_steps[i] = 0
                                out_iters[i] = 0
                                continue
                            f[_ID * W + l] = float(i)
                            f[_X * W + l] = dx
                            f[_Y * W + l] = dy
                            f[_Z * W + l] = dz
                            f[_T * W + l] = t0
                            f[_T1 * W + l] = t1
                            f[_TP * W + l] = -1.0
                            f[_MODE * W + l] = 0.0
                            f[_STEPS * W + l] = 0.0
                            f[_ITERS * W + l] = 0.0
                            _defer_start(f, l, ex + t0 * dx, ey + t0 * dy, ez + t0 * dz)
                            break
                    if f[_ID * W + l] < 0.0:
                        idle += 1
                if idle == W:
                    break
            _START(f, P)
            _PASSES_MARCH(f, P, np.int64(idle))
            ne = _ray_fixup(f, P, T, ex, ey, ez)
    return run


_TRACE = _make_trace()


#: tasks per thread of a primary-ray call: the last task's tail, where one thread idles, is
#: 1/16 of a thread's share (a whole image is one call; a task is a progress step)
TRACE_TASKS = 16


def trace_rays(eye, dirs, P, T, out_t, out_status, out_steps, out_iters, progress=None):
    """Packet twin of :func:`qjulia.fractal.kernels.trace_rays`: rays from eye (3,) along
    unit dirs (M, 3) float64 (C-contiguous; consecutive rays neighbours, e.g. image rows);
    fills out_t (M,) float64 (inf: miss), out_status (M,) uint8, out_steps (M,) int32 DE
    evaluations and out_iters (M,) int64 Julia iterations. progress(done, total): after
    tasks of the call (:func:`_run`), in the calling thread."""
    ensure_compiled(("trace",))
    if dirs.shape[0]:
        nt = task_layout(dirs.shape[0], per_thread=TRACE_TASKS)
        _run(_TRACE, nt, eye, dirs, P, T, nt, out_t, out_status, out_steps, out_iters, progress=progress)


# ---------------------------------------------------------------------------
# shadow rays


#: a shadow lane's light direction (fields of the surface kernel's Jacobian, unused by shadow rays)
_LX, _LY, _LZ = _J, _J + 1, _J + 2


@njit(inline="always", **_OPTS)
def _shadow_fixup(f, P, eps, softness, soft, step_scale, max_steps):
    """Vector step of every shadow lane whose orbit is done (scalar ``shadow_rays``):
    occluded (a DE not > eps, NaN and +inf included, gives 0), the soft-shadow
    minimum, the next point along the lane's light (GO: its orbit starts in the next
    :func:`_make_start`); END = 1 where the ray ends (occluded, left the ball, out of steps)."""
    dp = _de_params(P)
    ne = 0
    _lane_des(f, dp)
    for l in range(W):
        done = _orbit_done(f, l, dp[0], dp[1], True)
        de = f[_DE * W + l]
        busy = f[_ID * W + l] >= 0.0
        t = f[_T * W + l]
        res = f[_RES * W + l]
        steps0 = f[_STEPS * W + l]
        fx = done & busy
        steps = steps0 + 1.0
        occ = (not (de > eps)) | (de == math.inf)
        v = softness * de / t
        res_s = v if soft & (t > 0.0) & (v < res) else res
        res_n = 0.0 if occ else res_s
        step = step_scale * de
        step = eps if step < eps else step
        tn = t + step
        end = fx & (occ | (steps >= max_steps) | (tn > f[_T1 * W + l]))
        t_new = tn if fx else t
        f[_T * W + l] = t_new
        f[_RES * W + l] = res_n if fx else res
        f[_STEPS * W + l] = steps if fx else steps0
        f[_END * W + l] = 1.0 if end else 0.0
        ne += 1 if end else 0
        go = fx & (not end)
        _defer_where(f, l, go, f[_X * W + l] + t_new * f[_LX * W + l], f[_Y * W + l] + t_new * f[_LY * W + l],
                     f[_Z * W + l] + t_new * f[_LZ * W + l])
    return ne


def _make_shadow():
    @njit(nogil=True, **_OPTS)
    def run(tk, points, normals, at, lights, off, cull, P, R, eps, softness, soft, step_scale, max_steps, ntasks,
            out, out_steps):
        m = at.shape[0]
        size = _task_size(tk, m * lights.shape[0], SEG, ntasks)
        f = _lanes(P)
        pos = np.int64(0)
        ne = 1
        idle = 0
        while True:
            if ne > 0:
                idle = 0
                for l in range(W):
                    if f[_END * W + l] != 0.0:
                        f[_END * W + l] = 0.0
                        if f[_ID * W + l] >= 0.0:
                            out[int(f[_ID * W + l])] = f[_RES * W + l]
                            out_steps[int(f[_ID * W + l])] = int(f[_STEPS * W + l])
                        f[_ID * W + l] = -1.0
                        f[_N * W + l] = P[20]
                        while pos < size:
                            j = _job(tk, pos, SEG, ntasks)   # light j // m, from the point at[j % m]
                            pos += 1
                            li = 0
                            h = j
                            while h >= m:   # (no integer division: a few lights)
                                h -= m
                                li += 1
                            i = at[h]
                            lx = lights[li, 0]
                            ly = lights[li, 1]
                            lz = lights[li, 2]
                            px = points[i, 0]
                            py = points[i, 1]
                            pz = points[i, 2]
                            if cull:
                                nx = normals[i, 0]
                                ny = normals[i, 1]
                                nz = normals[i, 2]
                                if not ((_opaque(nx * lx) + _opaque(ny * ly)) + _opaque(nz * lz) > 0.0):
                                    out[j] = 1.0   # the light does not reach this face
                                    out_steps[j] = 0
                                    continue
                                px = _ray_point(px, off, nx)   # p + n off, numpy's roundings
                                py = _ray_point(py, off, ny)
                                pz = _ray_point(pz, off, nz)
                            t0, t1 = sphere_interval(px, py, pz, lx, ly, lz, R)
                            if max_steps < 1 or 0.0 > t1:
                                out[j] = 1.0
                                out_steps[j] = 0
                                continue
                            f[_ID * W + l] = float(j)
                            f[_X * W + l] = px
                            f[_Y * W + l] = py
                            f[_Z * W + l] = pz
                            f[_LX * W + l] = lx
                            f[_LY * W + l] = ly
                            f[_LZ * W + l] = lz
                            f[_T * W + l] = 0.0
                            f[_T1 * W + l] = t1
                            f[_RES * W + l] = 1.0
                            f[_STEPS * W + l] = 0.0
                            _defer_start(f, l, px + 0.0 * lx, py + 0.0 * ly, pz + 0.0 * lz)
                            break
                    if f[_ID * W + l] < 0.0:
                        idle += 1
                if idle == W:
                    break
            _START(f, P)
            _PASSES_MARCH(f, P, np.int64(idle))
            ne = _shadow_fixup(f, P, eps, softness, soft, step_scale, max_steps)
    return run


_SHADOW = _make_shadow()


def _shadow_call(points, normals, at, lights, off, cull, P, R, eps, softness, soft, step_scale, max_steps, out,
                 out_steps):
    ensure_compiled(("shadow",))
    jobs = at.shape[0] * lights.shape[0]
    if jobs:
        nt = task_layout(jobs)
        _run(_SHADOW, nt, points, normals, at, lights, float(off), bool(cull), P, float(R), float(eps),
             float(softness), bool(soft), float(step_scale), float(max_steps), nt, out, out_steps)


def shadow_rays(points, light, P, R, eps, softness, soft, step_scale, max_steps, out, out_steps):
    """Packet twin of :func:`qjulia.fractal.kernels.shadow_rays`: visibility in [0, 1] of
    the unit light direction (3,) from points (M, 3) float64 into out (M,) float64, and each
    ray's DE evaluations into out_steps (M,) int32."""
    m = points.shape[0]
    _shadow_call(points, points, np.arange(m), np.ascontiguousarray(light, np.float64).reshape(1, 3), 0.0, False, P,
                 R, eps, softness, soft, step_scale, max_steps, out, out_steps)


def hit_shadows(points, normals, at, lights, offset, P, R, eps, softness, soft, step_scale, max_steps, out,
                out_steps):
    """The renderer's shadow rays, every light in one call: out (L, M) float64 (C-contiguous)
    gets the visibility in [0, 1] of each unit light direction lights (L, 3) float64 from
    the points at rows at (M,) int64 of points (S, 3) float64 (the hit points), each moved
    off the surface along its unit normal, rows of normals (S, 3) float64, to
    p + (n * offset) (scene units; each product and sum rounded, as numpy computes
    ``p + n * offset``). Where the light does not reach the face, n . l <= 0 (computed as
    (n0 l0 + n1 l1) + n2 l2, each product and sum rounded), no ray is marched and the
    visibility is 1 (the shading multiplies it by zero there). Otherwise what
    :func:`shadow_rays` gives from the moved point, bit for bit (the same kernel). out_steps
    (L, M) int32 (C-contiguous): each ray's DE evaluations (0 where none was marched)."""
    if out.shape != (lights.shape[0], at.shape[0]) or not out.flags.c_contiguous:
        raise ValueError("out must be a C-contiguous (L, M) array")
    if out_steps.shape != out.shape or not out_steps.flags.c_contiguous:
        raise ValueError("out_steps must be a C-contiguous (L, M) array")
    _shadow_call(points, normals, at, lights, offset, True, P, R, eps, softness, soft, step_scale, max_steps,
                 out.reshape(-1), out_steps.reshape(-1))


# ---------------------------------------------------------------------------
# point batches: DE / iterations / orbit trap, escape potentials, analytic normals


#: what a point kernel computes per point (the three columns of its output rows)
_WHAT_DE, _WHAT_POTENTIAL = 0, 1


def _make_points(what):
    deriv = what != _WHAT_POTENTIAL
    trap = what == _WHAT_DE
    assert trap == deriv, "a point kernel's pass is _PASSES_DE (trap, deriv) or _PASSES_POT (neither)"

    @njit(nogil=True, **_OPTS)
    def run(tk, pts, P, level, nudge, ntasks, out):
        m = pts.shape[0]
        size = _task_size(tk, m, SEG, ntasks)
        scratch = m + 8 * tk  # the row this task's unfinished lanes write (a cache line apart)
        f = _lanes(P)
        dp = _de_params(P)
        maxit = P[20]
        bail2 = P[21]
        for l in range(W):
            f[_END * W + l] = 0.0
        while True:
            for l in range(W):  # results of the finished jobs, branch-free
                r = int(f[_ID * W + l]) if f[_END * W + l] != 0.0 else scratch
                out[r, 0] = f[_DE * W + l]
                out[r, 1] = f[_N * W + l]
                out[r, 2] = f[_RES * W + l]
            idle = _refill_points(f, pts, size, tk, ntasks, maxit, bail2, deriv)
            if idle == W:
                break
            _START(f, P)
            if deriv:
                _PASSES_DE(f, P, np.int64(idle))
            else:
                _PASSES_POT(f, P, np.int64(idle))
            for l in range(W):  # the values (vector): DE, potential or field; trap
                if what == _WHAT_POTENTIAL:
                    done = _orbit_done(f, l, maxit, bail2, False)
                    r2 = f[_R2 * W + l]
                    g = 0.5 * plog(r2) * _pow2m(f[_N * W + l])
                    v = -math.inf if r2 <= 0.0 else g
                else:
                    done, v = _lane_de(f, l, dp)
                f[_DE * W + l] = v
                if trap:
                    f[_RES * W + l] = math.sqrt(f[_TRAP * W + l])
                f[_END * W + l] = 1.0 if done & (f[_ID * W + l] >= 0.0) else 0.0
    return run


_POINTS = {w: _make_points(w) for w in (_WHAT_DE, _WHAT_POTENTIAL)}


def _run_points(what, pts, P, level=0.0, nudge=0.0):
    """(M, 3) float64 rows of the point kernel `what` at pts (M, 3) float64 (M > 0)."""
    ensure_compiled((("points", "potentials")[what],))
    m = pts.shape[0]
    nt = task_layout(m)
    out = np.empty((m + 8 * nt, 3))
    _run(_POINTS[what], nt, pts, P, float(level), float(nudge), nt, out)
    return out[:m]


def de_points(points, P, out_de, out_n, out_trap):
    """Packet twin of :func:`qjulia.fractal.kernels.de_points`: DE (M,) float64,
    iterations (M,) int64 and orbit trap min |q| (M,) float64 at points (M, 3) float64."""
    if points.shape[0]:
        r = _run_points(_WHAT_DE, points, P)
        out_de[:] = r[:, 0]
        out_n[:] = r[:, 1]
        out_trap[:] = r[:, 2]


def potentials(points, h, P, out):
    """Escape potential G = ln|q_n| / 2^n (scalar ``potential_point``) at the six points
    p +- h e_x, p +- h e_y, p +- h e_z of each of points (M, 3) float64: out (6, M)
    float64 in the order +x, -x, +y, -y, +z, -z (-inf where the orbit reached q = 0)."""
    m = points.shape[0]
    if m:
        pts = np.repeat(points[None], 6, axis=0)
        for k in range(3):
            pts[2 * k, :, k] = points[:, k] + h
            pts[2 * k + 1, :, k] = points[:, k] - h
        out[:] = _run_points(_WHAT_POTENTIAL, pts.reshape(-1, 3), P)[:, 0].reshape(6, m)


def _make_surface_passes(q3):
    """passes(f, P, jac, idle): passes of K iterations of two orbits from the same point on
    every lane until a fix-up is due (both orbits done on THRESH lanes, at least one of them
    busy; idle: the idle lanes): the DE orbit of :func:`_make_passes` (deriv, trap: scalar
    ``de_points``, which also stops when the derivative overflows) in EQ0..ETRAP, then the
    orbit and its 3 x 4 Jacobian (scalar ``normal_analytic``: rows rescaled by 1e-100 when an
    entry exceeds 1e100; it stops at escape or max iterations) in Q0..Q3, R2, N, J; each with
    its own operations, order and stop (the normal equals :func:`normals_analytic`'s bit for
    bit, the escape count :func:`de_points`'), in its own lane loop (one loop of both does not
    vectorise). jac: run the Jacobian's loop (False: a call of DE values alone, whose lanes
    have no Jacobian orbit). An ordinary function, as the passes of :func:`_make_passes`
    (numba's inlining of this pass in numba IR cost seconds of compile)."""
    @njit(**_OPTS)
    def passes(f, P, jac, idle):
        c0 = P[0]
        c1 = P[1]
        c2 = P[2]
        c3 = P[3]
        maxit = P[20]
        bail2 = P[21]
        while True:
            for l in range(W):
                e0 = f[_EQ0 * W + l]
                e1 = f[_EQ1 * W + l]
                e2 = f[_EQ2 * W + l]
                e3 = f[_EQ3 * W + l]
                ea = f[_EA * W + l]
                eb = f[_EB * W + l]
                er2 = f[_ER2 * W + l]
                edr2 = f[_EDR2 * W + l]
                en = f[_EN * W + l]
                etr = f[_ETRAP * W + l]
                for _ in range(K):
                    eact = (en < maxit) & (er2 <= bail2) & (edr2 <= DR2_LIMIT)
                    d2 = 4.0 * er2 * edr2
                    edr2 = d2 if eact else edr2
                    et = 2.0 * e0
                    m0 = (ea + c0) - eb
                    m1 = et * e1 + c1
                    m2 = et * e2 + c2
                    ma = m0 * m0
                    if q3:
                        m3 = et * e3 + c3
                        mb = m1 * m1 + (m2 * m2 + m3 * m3)
                        e3 = m3
                    else:
                        mb = m1 * m1 + m2 * m2
                    mr = ma + mb
                    e0 = m0   # unselected, as in _make_passes: nothing reads the DE orbit's q
                    e1 = m1
                    e2 = m2
                    ea = ma
                    eb = mb
                    er2 = mr if eact else er2
                    en = en + 1.0 if eact else en
                    etr = mr if (eact & (mr < etr)) else etr
                f[_EQ0 * W + l] = e0
                f[_EQ1 * W + l] = e1
                f[_EQ2 * W + l] = e2
                if q3:
                    f[_EQ3 * W + l] = e3
                f[_EA * W + l] = ea
                f[_EB * W + l] = eb
                f[_ER2 * W + l] = er2
                f[_EDR2 * W + l] = edr2
                f[_EN * W + l] = en
                f[_ETRAP * W + l] = etr
            nd = 0
            if not jac:
                for l in range(W):
                    nd += 0 if _e_active(f, l, maxit, bail2) else 1
            else:
                for l in range(W):
                    q0 = f[_Q0 * W + l]
                    q1 = f[_Q1 * W + l]
                    q2 = f[_Q2 * W + l]
                    q3v = f[_Q3 * W + l]
                    r2 = f[_R2 * W + l]
                    n = f[_N * W + l]
                    j00 = f[(_J + 0) * W + l]
                    j01 = f[(_J + 1) * W + l]
                    j02 = f[(_J + 2) * W + l]
                    j03 = f[(_J + 3) * W + l]
                    j10 = f[(_J + 4) * W + l]
                    j11 = f[(_J + 5) * W + l]
                    j12 = f[(_J + 6) * W + l]
                    j13 = f[(_J + 7) * W + l]
                    j20 = f[(_J + 8) * W + l]
                    j21 = f[(_J + 9) * W + l]
                    j22 = f[(_J + 10) * W + l]
                    j23 = f[(_J + 11) * W + l]
                    for _ in range(K):
                        act = (n < maxit) & (r2 <= bail2)
                        if q3:
                            k00 = 2.0 * (q0 * j00 - q1 * j01 - q2 * j02 - q3v * j03)
                            k03 = 2.0 * (q0 * j03 + j00 * q3v)
                            k10 = 2.0 * (q0 * j10 - q1 * j11 - q2 * j12 - q3v * j13)
                            k13 = 2.0 * (q0 * j13 + j10 * q3v)
                            k20 = 2.0 * (q0 * j20 - q1 * j21 - q2 * j22 - q3v * j23)
                            k23 = 2.0 * (q0 * j23 + j20 * q3v)
                        else:
                            k00 = 2.0 * (q0 * j00 - q1 * j01 - q2 * j02)
                            k10 = 2.0 * (q0 * j10 - q1 * j11 - q2 * j12)
                            k20 = 2.0 * (q0 * j20 - q1 * j21 - q2 * j22)
                            k03 = 0.0
                            k13 = 0.0
                            k23 = 0.0
                        k01 = 2.0 * (q0 * j01 + j00 * q1)
                        k02 = 2.0 * (q0 * j02 + j00 * q2)
                        k11 = 2.0 * (q0 * j11 + j10 * q1)
                        k12 = 2.0 * (q0 * j12 + j10 * q2)
                        k21 = 2.0 * (q0 * j21 + j20 * q1)
                        k22 = 2.0 * (q0 * j22 + j20 * q2)
                        big = max(max(max(abs(k00), abs(k01)), max(abs(k02), abs(k03))),
                                  max(max(max(abs(k10), abs(k11)), max(abs(k12), abs(k13))),
                                      max(max(abs(k20), abs(k21)), max(abs(k22), abs(k23)))))
                        sc = 1e-100 if big > 1e100 else 1.0
                        t = 2.0 * q0
                        if q3:
                            n0 = q0 * q0 - q1 * q1 - q2 * q2 - q3v * q3v + c0
                            n3 = t * q3v + c3
                        else:
                            n0 = q0 * q0 - q1 * q1 - q2 * q2 + c0
                            n3 = 0.0
                        n1 = t * q1 + c1
                        n2 = t * q2 + c2
                        if q3:
                            nr = n0 * n0 + n1 * n1 + n2 * n2 + n3 * n3
                        else:
                            nr = n0 * n0 + n1 * n1 + n2 * n2
                        j00 = k00 * sc if act else j00
                        j01 = k01 * sc if act else j01
                        j02 = k02 * sc if act else j02
                        j03 = k03 * sc if act else j03
                        j10 = k10 * sc if act else j10
                        j11 = k11 * sc if act else j11
                        j12 = k12 * sc if act else j12
                        j13 = k13 * sc if act else j13
                        j20 = k20 * sc if act else j20
                        j21 = k21 * sc if act else j21
                        j22 = k22 * sc if act else j22
                        j23 = k23 * sc if act else j23
                        q0 = n0 if act else q0
                        q1 = n1 if act else q1
                        q2 = n2 if act else q2
                        q3v = n3 if act else q3v
                        r2 = nr if act else r2
                        n = n + 1.0 if act else n
                    f[_Q0 * W + l] = q0
                    f[_Q1 * W + l] = q1
                    f[_Q2 * W + l] = q2
                    f[_Q3 * W + l] = q3v
                    f[_R2 * W + l] = r2
                    f[_N * W + l] = n
                    f[(_J + 0) * W + l] = j00
                    f[(_J + 1) * W + l] = j01
                    f[(_J + 2) * W + l] = j02
                    f[(_J + 3) * W + l] = j03
                    f[(_J + 4) * W + l] = j10
                    f[(_J + 5) * W + l] = j11
                    f[(_J + 6) * W + l] = j12
                    f[(_J + 7) * W + l] = j13
                    f[(_J + 8) * W + l] = j20
                    f[(_J + 9) * W + l] = j21
                    f[(_J + 10) * W + l] = j22
                    f[(_J + 11) * W + l] = j23
                    done = not (((n < maxit) & (r2 <= bail2)) | _e_active(f, l, maxit, bail2))
                    nd += 1 if done else 0
            if nd >= THRESH and nd > idle:
                return
    return passes


@njit(inline="always", **_OPTS)
def _e_active(f, l, maxit, bail2):
    """Whether lane l's DE orbit (EQ0..ETRAP) goes on."""
    return (f[_EN * W + l] < maxit) & (f[_ER2 * W + l] <= bail2) & (f[_EDR2 * W + l] <= DR2_LIMIT)


@njit(**_OPTS)
def _e_de(f, l, dp):
    """The DE of lane l's finished DE orbit (EQ0..ETRAP, started at PX, SY, SZ), as
    :func:`_lane_de` gives it for the orbit of a point kernel."""
    return _de_of(f[_ER2 * W + l], f[_EDR2 * W + l], f[_PX * W + l], dp)


@njit(**_OPTS)
def _ray_point(e, t, d):
    """e + t d as numpy computes it (two roundings, no FMA: see :func:`_opaque`)."""
    return e + _opaque(t * d)


def _make_surface(q3):
    # its orbit starts use q3; its pass is the general build (_PASSES_SURFACE), the only one compiled
    assert q3, "only the general (q3) build of the surface kernel exists: its pass is _PASSES_SURFACE"

    @njit(nogil=True, **_OPTS)
    def run(tk, pts, dirs, status, face_eye, jac, P, ntasks, out_n, out_esc, out_trap, out_de, eye, tray, rays):
        size = _task_size(tk, pts.shape[0], SEG, ntasks)
        maxit = P[20]
        dp = _de_params(P)
        f = _lanes(P)
        for l in range(W):
            f[_EN * W + l] = maxit
        pos = np.int64(0)
        ne = 1
        idle = 0
        while True:
            if ne > 0:
                idle = 0
                for l in range(W):
                    if f[_END * W + l] != 0.0:
                        f[_END * W + l] = 0.0
                        if f[_ID * W + l] >= 0.0 and not jac:   # a DE value
                            i = int(f[_ID * W + l])
                            out_de[i] = _e_de(f, l, dp)
                            out_esc[i] = int(f[_EN * W + l])
                            out_trap[i] = math.sqrt(f[_ETRAP * W + l])
                        elif f[_ID * W + l] >= 0.0:
                            i = int(f[_ID * W + l])
                            q0 = f[_Q0 * W + l]
                            q1 = f[_Q1 * W + l]
                            q2 = f[_Q2 * W + l]
                            q3v = f[_Q3 * W + l]
                            g0 = (q0 * f[(_J + 0) * W + l] + q1 * f[(_J + 1) * W + l]
                                  + q2 * f[(_J + 2) * W + l] + q3v * f[(_J + 3) * W + l])
                            g1 = (q0 * f[(_J + 4) * W + l] + q1 * f[(_J + 5) * W + l]
                                  + q2 * f[(_J + 6) * W + l] + q3v * f[(_J + 7) * W + l])
                            g2 = (q0 * f[(_J + 8) * W + l] + q1 * f[(_J + 9) * W + l]
                                  + q2 * f[(_J + 10) * W + l] + q3v * f[(_J + 11) * W + l])
                            nn = math.sqrt(g0 * g0 + g1 * g1 + g2 * g2)
                            if nn > 0.0 and nn < math.inf:
                                out_n[i, 0] = g0 / nn
                                out_n[i, 1] = g1 / nn
                                out_n[i, 2] = g2 / nn
                            elif face_eye:   # no gradient (interior start, critical point): face the eye
                                out_n[i, 0] = -f[_X * W + l]
                                out_n[i, 1] = -f[_Y * W + l]
                                out_n[i, 2] = -f[_Z * W + l]
                            else:
                                out_n[i, 0] = 0.0
                                out_n[i, 1] = 0.0
                                out_n[i, 2] = 0.0
                            out_esc[i] = int(f[_EN * W + l])
                            out_trap[i] = math.sqrt(f[_ETRAP * W + l])
                        f[_ID * W + l] = -1.0
                        f[_N * W + l] = maxit
                        f[_EN * W + l] = maxit
                        while pos < size:
                            i = _job(tk, pos, SEG, ntasks)
                            pos += 1
                            if jac and status[i] == MISS:
                                pts[i, 0] = math.nan
                                pts[i, 1] = math.nan
                                pts[i, 2] = math.nan
                                out_n[i, 0] = 0.0
                                out_n[i, 1] = 0.0
                                out_n[i, 2] = 0.0
                                out_esc[i] = 0
                                out_trap[i] = 0.0
                                continue
                            f[_ID * W + l] = float(i)
                            if rays:   # the hit point eye + t d, rounded as numpy rounds it
                                x = _ray_point(eye[0], tray[i], dirs[i, 0])
                                y = _ray_point(eye[1], tray[i], dirs[i, 1])
                                z = _ray_point(eye[2], tray[i], dirs[i, 2])
                                pts[i, 0] = x
                                pts[i, 1] = y
                                pts[i, 2] = z
                            else:
                                x = pts[i, 0]
                                y = pts[i, 1]
                                z = pts[i, 2]
                            f[_PX * W + l] = x
                            if jac:
                                f[_X * W + l] = dirs[i, 0]
                                f[_Y * W + l] = dirs[i, 1]
                                f[_Z * W + l] = dirs[i, 2]
                            q0 = P[4] + x * P[8] + y * P[12] + z * P[16]
                            q1 = P[5] + x * P[9] + y * P[13] + z * P[17]
                            q2 = P[6] + x * P[10] + y * P[14] + z * P[18]
                            q3v = P[7] + x * P[11] + y * P[15] + z * P[19]
                            f[_Q0 * W + l] = q0
                            f[_Q1 * W + l] = q1
                            f[_Q2 * W + l] = q2
                            f[_Q3 * W + l] = q3v
                            f[_R2 * W + l] = q0 * q0 + q1 * q1 + q2 * q2 + q3v * q3v
                            f[_N * W + l] = 0.0 if jac else maxit   # values alone: no Jacobian orbit
                            for r in range(12):
                                f[(_J + r) * W + l] = P[8 + r]
                            # the DE orbit's start (_make_start)
                            a = q0 * q0
                            if q3:
                                b = q1 * q1 + (q2 * q2 + q3v * q3v)
                            else:
                                b = q1 * q1 + q2 * q2
                            f[_EQ0 * W + l] = q0
                            f[_EQ1 * W + l] = q1
                            f[_EQ2 * W + l] = q2
                            f[_EQ3 * W + l] = q3v if q3 else 0.0
                            f[_EA * W + l] = a
                            f[_EB * W + l] = b
                            f[_ER2 * W + l] = a + b
                            f[_EDR2 * W + l] = 1.0
                            f[_EN * W + l] = 0.0
                            f[_ETRAP * W + l] = a + b
                            break
                    if f[_ID * W + l] < 0.0:
                        idle += 1
                if idle == W:
                    break
            _PASSES_SURFACE(f, P, jac, np.int64(idle))
            ne = 0
            for l in range(W):
                done = not (((f[_N * W + l] < maxit) & (f[_R2 * W + l] <= P[21]))
                            | ((f[_EN * W + l] < maxit) & (f[_ER2 * W + l] <= P[21])
                               & (f[_EDR2 * W + l] <= DR2_LIMIT)))
                e = done & (f[_ID * W + l] >= 0.0)
                f[_END * W + l] = 1.0 if e else 0.0
                ne += 1 if e else 0
    return run


_PASSES_SURFACE = _general(_make_surface_passes)
_SURFACE = _general(_make_surface)


def hit_surface(pts, dirs, status, P, out_n, out_esc, out_trap, eye=None, t=None):
    """What the renderer needs at the hits of traced rays, in one pass over the rays: pts (M, 3)
    float64 the rays' hit points, dirs (M, 3) their unit directions, status (M,) uint8 the
    tracer's; for each hit, the unit outward analytic normal into out_n (M, 3) float64 (minus
    the ray direction where the gradient vanishes or is not finite: the surface faces the eye),
    the escape count of its DE orbit into out_esc (M,) int32 and the orbit trap min |q| into
    out_trap (M,) float64; each miss gets NaN in pts (in place) and 0, 0, 0. With eye (3,) and
    t (M,) float64 (the tracer's distances), pts is an output: the kernel writes each hit's
    point eye + t d there, rounded as numpy rounds ``eye + t[:, None] * dirs`` (no FMA), in
    the same pass. The normals are :func:`normals_analytic`'s bit for bit (with the fallback of
    :func:`qjulia.march.tracer.trace`), the escape counts :func:`de_points`' and its traps to
    rounding (the FMA contractions LLVM picks differ between the kernels' code, as they do
    between de_points and the scalar kernel)."""
    ensure_compiled(("normals",))
    if pts.shape[0]:
        nt = task_layout(pts.shape[0])
        rays = eye is not None
        _run(_SURFACE, nt, pts, dirs, status, True, True, P, nt, out_n, out_esc, out_trap, np.empty(1),
             np.ascontiguousarray(eye, np.float64) if rays else np.zeros(3), t if rays else np.zeros(1), rays)


def normals_analytic(points, P, out):
    """Packet twin of :func:`qjulia.fractal.kernels.normal_analytic` over points (M, 3)
    float64: unit outward normals into out (M, 3) float64, (0, 0, 0) where the
    gradient vanishes or is not finite (the kernel of :func:`hit_surface`)."""
    ensure_compiled(("normals",))
    m = points.shape[0]
    if m:
        nt = task_layout(m)
        _run(_SURFACE, nt, points, points, np.ones(m, np.uint8), False, True, P, nt, out, np.empty(m, np.int32),
             np.empty(m), np.empty(1), np.zeros(3), np.zeros(1), False)


def surface_values(points, P, out_de, out_n, out_trap):
    """:func:`de_points` on the kernel of :func:`hit_surface` (without its normals), so that a
    render needs no points kernel (the renderer's ao "de" samples): DE (M,) float64, escape
    iterations (M,) int32 and orbit trap min |q| (M,) float64 at points (M, 3) float64. The
    same operations as de_points', equal to rounding (FMA contractions; tests/fractal)."""
    ensure_compiled(("normals",))
    m = points.shape[0]
    if m:
        nt = task_layout(m)
        _run(_SURFACE, nt, points, points, np.zeros(1, np.uint8), False, False, P, nt, np.empty((1, 3)), out_n,
             out_trap, out_de, np.zeros(3), np.zeros(1), False)


# ---------------------------------------------------------------------------
# the mesher: field samples at grid indices, and the seed-line march


@njit(cache=True, error_model="numpy")
def _grid_point(lo, i, h):
    """lo + i h, rounded as the scalar ``field_sample`` and numpy round it (two roundings, no
    FMA). Compiling this helper without contraction is not enough: LLVM inlines it into the
    kernels, whose fastmath {'contract'} flags its product and sum (the kernels' IR) and fuses
    them into one FMA, a sample an ulp off in about 30 % of the coordinates; the product goes
    through :func:`_opaque`, which nothing fuses across (:func:`_ray_point`)."""
    return _ray_point(lo, i, h)


@njit(inline="always", **_OPTS)
def _field_value(de, level, nudge):
    """The scalar ``field_sample``'s value from a DE: float32 f = DE - level, a
    non-finite DE inside (f = -level), values within nudge of 0 pushed to +-nudge."""
    d = de if de < math.inf else 0.0
    v = d - level
    if abs(v) < nudge:
        v = -nudge if v < 0.0 else nudge
    return np.float32(v)


def _make_subblocks():
    @njit(nogil=True, **_OPTS)
    def run(tk, values, origins, slots, subs, sb, lo, h, n, level, nudge, P, ntasks, out_evals):
        nsub = slots.shape[0]
        e = sb + 1
        f = _lanes(P)
        lo0 = lo[0]
        lo1 = lo[1]
        lo2 = lo[2]
        hv = np.float32(h)
        size = _task_size(tk, nsub, SSEG, ntasks)  # segments of SSEG sub-blocks, round-robin
        p = np.int64(0)
        t = _job(tk, p, SSEG, ntasks)  # the current sub-block; cursor (i, j, k) in it
        i = 0
        j = 0
        k = 0
        cnt = 0
        ne = 1
        idle = 0
        while True:
            if ne > 0:
                idle = 0
                for l in range(W):
                    if f[_END * W + l] != 0.0:
                        f[_END * W + l] = 0.0
                        if f[_ID * W + l] >= 0.0:  # the finished sample, at its block index
                            values[int(f[_X * W + l]), int(f[_Y * W + l]), int(f[_Z * W + l]),
                                   int(f[_T * W + l])] = _field_value(f[_DE * W + l], level, nudge)
                        f[_ID * W + l] = -1.0
                        f[_N * W + l] = P[20]
                        while p < size:  # the next sample still NaN (not known, not claimed)
                            s = slots[t]
                            a = subs[t, 0] * sb + i
                            b = subs[t, 1] * sb + j
                            c = subs[t, 2] * sb + k
                            tt = t
                            last = (i == e - 1) & (j == e - 1) & (k == e - 1)
                            k += 1
                            if k == e:
                                k = 0
                                j += 1
                                if j == e:
                                    j = 0
                                    i += 1
                                    if i == e:
                                        i = 0
                                        p += 1
                                        t = _job(tk, p, SSEG, ntasks)
                            take = False
                            if np.isnan(values[s, a, b, c]):
                                cnt += 1
                                gi = origins[s, 0] + a
                                gj = origins[s, 1] + b
                                gk = origins[s, 2] + c
                                if gi <= 0 or gj <= 0 or gk <= 0 or gi >= n or gj >= n or gk >= n:
                                    values[s, a, b, c] = hv
                                else:
                                    values[s, a, b, c] = np.inf  # claimed: a shared sample is listed once
                                    take = True
                            if last:  # one write per sub-block (counting in place would share cache lines)
                                out_evals[tt] = cnt
                                cnt = 0
                            if not take:
                                continue
                            f[_ID * W + l] = float(tt)
                            f[_X * W + l] = s
                            f[_Y * W + l] = a
                            f[_Z * W + l] = b
                            f[_T * W + l] = c
                            _defer_start(f, l, _grid_point(lo0, gi, h), _grid_point(lo1, gj, h),
                                         _grid_point(lo2, gk, h))
                            break
                    if f[_ID * W + l] < 0.0:
                        idle += 1
                if idle == W:
                    break
                _START(f, P)
            _PASSES_MARCH(f, P, np.int64(idle))
            ne = _de_fixup(f, P)
    return run


_SUBBLOCKS = _make_subblocks()


def eval_subblocks(values, origins, slots, subs, sb, lo, h, n, level, nudge, P, out_evals):
    """Packet twin of :func:`qjulia.fractal.grid_kernels.eval_subblocks` (same arguments and
    results): the NaN samples of sub-blocks subs[t] of blocks slots[t] in values (K, m, m,
    m) float32, evaluated at their global grid index; out_evals[t] (int64, zeroed here):
    samples task t evaluated. Segments of SSEG sub-blocks are dealt round-robin to the
    tasks, whose lanes take their samples in order; a sample two sub-blocks share is evaluated once,
    unless two threads reach it at the same time (both then write the same value)."""
    ensure_compiled(("subblocks",))
    out_evals[:] = 0
    if slots.shape[0]:
        nt = task_layout(slots.shape[0], SSEG)
        _run(_SUBBLOCKS, nt, values, origins, slots, subs, int(sb), lo, float(h), int(n), float(level), float(nudge),
                       P, nt, out_evals)


# the mesher's line state: floats in f (value at i, at a, at j), integers in g[row, lane]
_LV, _LVA, _LW = 17, 18, 19
_GPH, _GI, _GJ, _GM, _GA, _GCNT, _GEV, _GLINE = 0, 1, 2, 3, 4, 5, 6, 7


@njit(**_OPTS)
def _line_run(f, g, l, val, have, starts, axis, lo, h, n, step_scale, near, out_edges, out_count, out_evals):
    """Advance line lane l (the scalar ``march_lines`` as a state machine) until it needs
    an orbit (True: started) or the line is done (False: counts written).

    val: the field value of the sample requested last (have=True). Phases: 4 the line's
    first sample, 0 the sample at the jump target j, 1 a re-scan sample at m < j, 2 jump
    on from i, 3 the next re-scan step. Samples on the grid's border need no orbit
    (their value is h) and are consumed at once.
    """
    cap = out_edges.shape[1]
    line = g[_GLINE, l]
    ph = g[_GPH, l]
    i = g[_GI, l]
    j = g[_GJ, l]
    m = g[_GM, l]
    a = g[_GA, l]
    cnt = g[_GCNT, l]
    ev = g[_GEV, l]
    v = f[_LV * W + l]
    va = f[_LVA * W + l]
    w = f[_LW * W + l]
    b0 = starts[line, 0]
    b1 = starts[line, 1]
    b2 = starts[line, 2]
    while True:
        if have:
            have = False
            if ph == 4:
                i = 0
                v = val
                ph = 2
            elif ph == 0:
                w = val
                if (w < 0) != (v < 0):
                    if j == i + 1:
                        if cnt < cap:
                            out_edges[line, cnt] = i
                        cnt += 1
                        i = j
                        v = w
                        ph = 2
                    else:
                        a = i
                        va = v
                        m = i + 1
                        ph = 3
                else:
                    i = j
                    v = w
                    ph = 2
            else:
                if (val < 0) != (va < 0):
                    if cnt < cap:
                        out_edges[line, cnt] = a
                    cnt += 1
                a = m
                va = val
                m += 1
                ph = 3
        s = 0
        if ph == 3:
            if m == j:
                if (w < 0) != (va < 0):
                    if cnt < cap:
                        out_edges[line, cnt] = a
                    cnt += 1
                i = j
                v = w
                ph = 2
            else:
                s = m
                ph = 1
        if ph == 2:
            if i >= n:
                out_count[line] = cnt
                out_evals[line] = ev
                return False
            j = jump_target(i, v, h, n, step_scale, near)
            s = j
            ph = 0
        # request the sample at index s along the axis
        ev += 1
        gi = s if axis == 0 else b0
        gj = s if axis == 1 else b1
        gk = s if axis == 2 else b2
        if gi <= 0 or gj <= 0 or gk <= 0 or gi >= n or gj >= n or gk >= n:
            val = float(np.float32(h))
            have = True
            continue
        g[_GPH, l] = ph
        g[_GI, l] = i
        g[_GJ, l] = j
        g[_GM, l] = m
        g[_GA, l] = a
        g[_GCNT, l] = cnt
        g[_GEV, l] = ev
        f[_LV * W + l] = v
        f[_LVA * W + l] = va
        f[_LW * W + l] = w
        _defer_start(f, l, _grid_point(lo[0], gi, h), _grid_point(lo[1], gj, h), _grid_point(lo[2], gk, h))
        return True


def _make_lines():
    @njit(nogil=True, **_OPTS)
    def run(tk, starts, axis, lo, h, n, level, nudge, step_scale, near, P, ntasks, out_edges, out_count,
            out_evals):
        size = _task_size(tk, starts.shape[0], LSEG, ntasks)
        f = _lanes(P)
        g = np.zeros((8, W), np.int64)
        pos = np.int64(0)
        ne = 1
        idle = 0
        while True:
            if ne > 0:
                idle = 0
                for l in range(W):
                    if f[_END * W + l] != 0.0:
                        f[_END * W + l] = 0.0
                        have = f[_ID * W + l] >= 0.0   # the sample it asked for, else a new line
                        val = float(_field_value(f[_DE * W + l], level, nudge))
                        busy = False
                        while True:
                            if not have:
                                if pos >= size:
                                    break
                                g[_GLINE, l] = _job(tk, pos, LSEG, ntasks)
                                g[_GPH, l] = 4
                                g[_GCNT, l] = 0
                                g[_GEV, l] = 0
                                g[_GJ, l] = 0
                                pos += 1
                            busy = _line_run(f, g, l, val, have, starts, axis, lo, h, n, step_scale, near,
                                             out_edges, out_count, out_evals)
                            if busy:
                                break
                            have = False
                        f[_ID * W + l] = float(g[_GLINE, l]) if busy else -1.0
                        if not busy:
                            f[_N * W + l] = P[20]
                    if f[_ID * W + l] < 0.0:
                        idle += 1
                if idle == W:
                    break
                _START(f, P)
            _PASSES_MARCH(f, P, np.int64(idle))
            ne = _de_fixup(f, P)
    return run


_LINES = _make_lines()


def march_lines(starts, axis, lo, h, n, level, nudge, step_scale, near, P, out_edges, out_count, out_evals):
    """Packet twin of :func:`qjulia.fractal.grid_kernels.march_lines` (same arguments and
    outputs): sign changes of the field along the grid lines starts (L, 3) int64."""
    ensure_compiled(("lines",))
    if starts.shape[0]:
        nt = task_layout(starts.shape[0], LSEG)
        _run(_LINES, nt, starts, int(axis), lo, float(h), int(n), float(level), float(nudge),
                          float(step_scale), float(near), P, nt, out_edges, out_count, out_evals)


# ---------------------------------------------------------------------------
# the compile phase: load the kernels from numba's cache, or compile them (first run)

#: the logger of the compile phase (INFO records; the CLI shows them on stderr)
log = logging.getLogger("qjulia.compile")


def _prime(kind: str) -> None:
    """Call one kernel on one job of no work (argument types as in production), so numba
    loads it from its cache or compiles it."""
    P = np.zeros(25)
    P[20] = 1.0
    P[21] = 4.0
    p1 = np.zeros((1, 3))
    i1 = np.zeros(1, np.int64)
    if kind == "trace":
        _TRACE(0, np.ones(3), p1, P, np.zeros(7), 1, np.zeros(1), np.zeros(1, np.uint8),
                   np.zeros(1, np.int32), i1)
    elif kind == "shadow":
        _SHADOW(0, p1 + 9.0, p1, i1, np.ones((1, 3)), 0.0, False, P, 1.0, 1e-3, 16.0, True, 1.0, 1.0, 1, np.zeros(1),
                np.zeros(1, np.int32))
    elif kind in ("points", "potentials"):
        _POINTS[("points", "potentials").index(kind)](0, p1, P, 0.0, 0.0, 1, np.zeros((2, 3)))
    elif kind == "subblocks":
        _SUBBLOCKS(0, np.zeros((1, 2, 2, 2), np.float32), np.zeros((1, 3), np.int64), i1, np.zeros((1, 3), np.int64),
                       1, np.zeros(3), 1.0, 1, 0.0, 0.0, P, 1, np.zeros(1, np.int64))
    elif kind == "normals":
        _SURFACE(0, p1, p1, np.ones(1, np.uint8), False, True, P, 1, np.zeros((1, 3)), np.zeros(1, np.int32),
                 np.zeros(1), np.zeros(1), np.zeros(3), np.zeros(1), False)
    elif kind == "lines":
        _LINES(0, np.zeros((1, 3), np.int64), 0, np.zeros(3), 1.0, 1, 0.0, 0.0, 0.5, 2.0, P, 1,
                   np.zeros((1, 1), np.int64), i1, np.zeros(1, np.int64))
    elif kind in _REGISTERED:
        _REGISTERED[kind]()
    else:
        raise ValueError(f"unknown packet kernel {kind!r}; one of {KERNELS + tuple(_REGISTERED)}")


@njit(cache=True)
def _numba_ready():
    """A trivial kernel: its first call makes numba set up its CPU target."""
    return 0


#: the packet kernel families, as named by :func:`ensure_compiled`
KERNELS = ("trace", "shadow", "points", "potentials", "normals", "subblocks", "lines")
_REGISTERED: dict = {}   # kernels of higher layers (register_kernel): name -> prime()


def register_kernel(kind: str, prime) -> None:
    """Let :func:`ensure_compiled` load a kernel of a higher layer (the shading kernel of
    qjulia.rendering.kernels) under the name kind: prime() calls it once on no work with the
    argument types of production, as :func:`_prime` does for the packet kernels."""
    if kind in KERNELS:
        raise ValueError(f"{kind!r} is a packet kernel")
    _REGISTERED[kind] = prime
_READY: set = set()   # kinds loaded in this process (numba's dispatchers hold the code)
_READY_LOCK = threading.Lock()


def ensure_compiled(kinds) -> float:
    """Load the packet kernels `kinds` (names from KERNELS) from numba's on-disk cache, or
    compile them on the first run (seconds each, ``tools/bench_compile.py``); the same
    kernels serve every scene. Returns the seconds spent (0 when already loaded in this
    process).

    A compilation is told by numba's own compile events (sent only for a kernel that is not
    in its cache), never guessed from the time a load takes: the first one is announced on
    the ``qjulia.compile`` logger (INFO) when it starts, and the count and seconds when the
    load ends; a load from the cache is silent however long it takes.
    """
    with _READY_LOCK:
        todo = [k for k in kinds if k not in _READY]
        if not todo:
            return 0.0
        t0 = time.perf_counter()
        with target_start():   # without the optional dependencies no kernel uses, where the command asks
            _numba_ready()     # numba's own first-use setup (~0.4 s, cached or not) is not a compile
        tally = compile_tally()
        k0 = tally.kernels
        with watch_compiles(_Announce()):
            for k in todo:
                _prime(k)
                _READY.add(k)
        dt = time.perf_counter() - t0
        n = tally.kernels - k0
        if n:
            log.info("compiled %d numba kernel%s in %.1f s", n, "s" if n > 1 else "", dt)
        return dt


class _Announce(Reporter):
    """Says on the ``qjulia.compile`` logger, once, that numba has started compiling."""

    def on_compiling(self, kernel: str) -> None:
        log.info("compiling the numba kernels (first run; they are cached for later runs) ...")
