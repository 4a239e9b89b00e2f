"""``FKSolver``: forward kinematics for a controller in Python, batch or frame by frame.

``solve`` runs a whole trajectory (frames in parallel); ``step`` solves one
frame in one call of a compiled kernel, warm-started from the last converged
frames, with buffers allocated once in the constructor, so a control loop pays
no allocation beyond the small result; ``step_into`` writes the pose into the
caller's array and allocates nothing. Both run the one FK kernel of
``kernels.py`` that ``mastic fk`` runs.

One instance may be shared by threads: ``step``, ``step_into`` and ``reset``
hold the instance's lock while they use its buffers, so concurrent calls run
one after the other and never see each other's frame. They share one warm
start, though: give each stream of frames its own solver.

Example
-------
>>> import masticate_cli as mc
>>> solver = mc.FKSolver(order=3, tol=1e-10)
>>> out = solver.step(lengths_m)           # (6,) metres
>>> out.pose, out.status, out.iterations   # (6,) m/rad, 'converged', 1
"""

from __future__ import annotations

import threading
from pathlib import Path

import numpy as np

from ..errors import UsageError
from ..options import GUESSES, FKOptions, as_whole, check_solver_settings
from . import kernels
from .fk import (
    STATUSES,
    FKResult,
    kernel_settings,
    set_threads,
    solve_fk,
    solve_fk_sequential,
)
from .geometry import Geometry, load_geometry

_F64 = np.dtype(np.float64)
_NDARRAY = np.ndarray  # a module name: 0.01 us less per call than np.ndarray


def _plain(a) -> bool:
    # The step kernel's one array type, checked in 0.1 us: a C-contiguous, aligned,
    # writeable float64 ndarray. Anything else would make numba's dispatcher look for
    # a match for 0.1 ms before refusing it (compiling is off: kernels.step_kernel).
    return type(a) is np.ndarray and a.dtype is _F64 and a.flags.carray


def _writable_floats(out) -> bool:
    # What step_into can copy a pose into: a list, or a writeable real or complex
    # array of one dimension and at least 6 entries.
    if isinstance(out, list):
        return len(out) >= 6
    return (
        isinstance(out, np.ndarray)
        and out.dtype.kind in "fc"
        and out.flags.writeable
        and out.ndim == 1
        and len(out) >= 6
    )


def _bad_out(out) -> UsageError:
    if isinstance(out, np.ndarray):
        kind = "an array" if out.flags.writeable else "a read-only array"
        found = f"{kind} of dtype {out.dtype} and shape {out.shape}"
    else:
        found = f"{type(out).__name__} of shape {np.shape(out)}"
    return UsageError(f"out must be a writeable float array of 6, got {found}", param="out")


class StepResult:
    """One frame of ``FKSolver.step``.

    pose : (6,) float, m/rad -- NaN for invalid_input
    status : str -- one of fk.STATUSES
    iterations : int
    residual : float, metres -- max |leg-length error| at ``pose``
    """

    # A slotted class with a plain __init__, not a frozen dataclass: its construction
    # took a third of step's time (frozen fields are set through object.__setattr__).
    __slots__ = ("iterations", "pose", "residual", "status")

    def __init__(self, pose: np.ndarray, status: str, iterations: int, residual: float):
        self.pose, self.status, self.iterations, self.residual = pose, status, iterations, residual

    def __repr__(self) -> str:
        """Show the four fields."""
        return (
            f"StepResult(pose={self.pose!r}, status={self.status!r}, "
            f"iterations={self.iterations!r}, residual={self.residual!r})"
        )

    @property
    def converged(self) -> bool:
        """Tell whether this frame converged."""
        return self.status == "converged"


def _guess(guess, frames: int) -> np.ndarray:
    # An array guess: real numbers, one pose or one a frame (a UsageError otherwise).
    arr = np.asarray(guess)
    if arr.dtype == bool or np.iscomplexobj(arr) or arr.dtype.kind not in "iuf":
        raise UsageError(f"guess must be real numbers (m/rad), got {arr.dtype}", param="guess")
    if arr.shape not in ((6,), (1, 6), (frames, 6)):
        raise UsageError(
            f"guess must be (6,) or ({frames}, 6) poses in m/rad, got shape {arr.shape}",
            param="guess",
        )
    return arr.astype(float)


class FKSolver:
    """The hybrid FK solver (network guess + Newton-type iteration of order k).

    Parameters
    ----------
    geometry : Geometry or None -- default: the bundled jaw (``load_geometry()``)
    model : network.MLP or None -- default: the bundled network for ``geometry``
    order : int in 2..8 -- 2 Newton (Eq. 5), 3 Darvishi-Barati (Eq. 13-14)
    tol : float -- stop tolerance in the unit of ``stop``
    stop : "step" | "scaled" | "residual" (options.STOP_RULES)
    max_iter : int -- iteration cap per frame
    threads : int or None -- threads for ``solve`` (None: all cores)
    fallback : bool -- Levenberg-Marquardt for frames whose residual grows

    ``step`` starts from the pose extrapolated from the last two converged frames
    in a row, where that predicts the lengths better than the last pose does (not
    at a hold, nor on jittery lengths), else from the last converged pose; the
    network starts the first frame, the frame after a failure, and a frame whose
    lengths moved more than the geometry's ``[solver] warm_start_jump_mm`` on some
    leg. NaN lengths give ``invalid_input`` and keep the last converged pose (the
    next frame starts from it); lengths no pose reaches give
    ``no_solution`` (or another failure status) and the next frame starts
    afresh. Neither raises.

    Thread safety: an instance may be shared; its lock makes concurrent ``step``
    calls run one at a time (each sees only its own frame), with one warm start
    for all of them.
    """

    def __init__(
        self,
        geometry: Geometry | None = None,
        model=None,
        *,
        order: int = FKOptions.order,
        tol: float = FKOptions.tol,
        stop: str = FKOptions.stop,
        max_iter: int = FKOptions.max_iter,
        threads: int | None = None,
        fallback: bool = True,
    ):
        order, max_iter = as_whole(order), as_whole(max_iter)
        check_solver_settings(order=order, tol=tol, stop=stop, max_iter=max_iter)
        self._geometry = geometry if geometry is not None else load_geometry()
        if isinstance(model, (str, Path)):  # a model file, as forward_kinematics takes it
            from .network import load_model

            model = load_model(model, geometry=self.geometry)
        if model is None:
            from ..errors import ModelMismatchError
            from .network import load_model

            try:
                model = load_model(geometry=self._geometry)
            except ModelMismatchError:
                model = None  # no bundled network for it: guess="rest" and arrays still work
        self._model = model
        # Read-only after this (properties below): step's kernel holds them in its buffers.
        self._settings = dict(order=order, tol=tol, stop=stop, max_iter=max_iter, fallback=fallback)
        self.threads = set_threads(threads)
        g = self.geometry
        self._skull = np.ascontiguousarray(g.skull, dtype=np.float64)
        self._mandible = np.ascontiguousarray(g.mandible, dtype=np.float64)
        self._radius = g.size()
        self._net = None if model is None else kernels.net_arrays(model)
        self._cfg = kernel_settings(
            order, tol, stop, max_iter, fallback, self._radius, g.warm_start_jump_m
        )
        self._rest = np.ascontiguousarray(g.rest_pose, dtype=np.float64)
        # Re-entrant: lengths whose __array__ steps this solver would otherwise hang it.
        self._lock = threading.RLock()
        self._F = self._I = None  # step()'s workspace, built by the first step (_workspace)
        self._kernel = None
        self._scalar_kernel = None  # the scalar kernel's step, loaded when a frame needs it
        # (kernel, F, I) once a checked call found its arrays _plain: from then on, native
        # float64 ndarrays go to the kernel with no check in Python, and numba's
        # dispatcher checks the rest (step, step_into). None: the next call is checked.
        # One attribute: each costs 0.03 us of a 2 us call (measured).
        self._call = None

    # The settings, fixed at construction: step() packs them into its kernel's buffers,
    # so a solver whose settings changed would step with the old ones (make a new one).
    geometry = property(lambda self: self._geometry, doc="The geometry (Geometry), fixed.")
    order = property(lambda self: self._settings["order"], doc="Newton order k, fixed.")
    tol = property(lambda self: self._settings["tol"], doc="Stop tolerance, fixed.")
    stop = property(lambda self: self._settings["stop"], doc="Stop rule, fixed.")
    max_iter = property(lambda self: self._settings["max_iter"], doc="Iteration cap, fixed.")
    fallback = property(lambda self: self._settings["fallback"], doc="LM fallback, fixed.")

    @property
    def model(self):
        """The initial-guess network (network.MLP).

        Raises ModelMismatchError when none was given and none is bundled for the
        geometry: then only ``solve(guess="rest")`` or an array guess can run.
        """
        if self._model is None:
            from .network import load_model

            self._model = load_model(geometry=self.geometry)  # raises, naming the geometry
        return self._model

    def _kw(self) -> dict:
        return dict(
            order=self.order,
            tol=self.tol,
            stop=self.stop,
            max_iter=self.max_iter,
            fallback=self.fallback,
            radius=self._radius,
        )

    def solve(self, lengths: np.ndarray, guess="nn") -> FKResult:
        """Solve a trajectory: lengths (T, 6) metres -> FKResult (poses m/rad).

        guess : "nn" (network), "rest" (the rest pose), "previous" (warm start
            along the trajectory, sequential by nature) or an array (6,) or (T, 6).
            Frames that fail are retried from other starts and every frame is
            flagged for workspace and branch (``kinematics.plausibility.trusted_fk``).
        """
        from .plausibility import check_lengths_units, trusted_fk

        g = self.geometry
        lengths = check_lengths_units(lengths, g)
        model = None
        if isinstance(guess, str):
            if guess not in GUESSES:
                raise UsageError(
                    f"guess must be one of {', '.join(GUESSES)} or an array, got {guess!r}",
                    param="guess",
                )
            model = None if guess == "rest" else self.model
        result = self._solve(lengths, guess, model)
        return trusted_fk(result, lengths, g, guess=guess, model=model, solver=self._kw())

    def _solve(self, lengths, guess, model) -> FKResult:
        g = self.geometry
        if isinstance(guess, str) and guess == "previous":
            return solve_fk_sequential(
                lengths,
                g.skull,
                g.mandible,
                g.rest_pose,
                model=model,
                jump_m=g.warm_start_jump_m,
                **self._kw(),
            )
        if isinstance(guess, str) and guess == "nn":
            return solve_fk(
                lengths, g.skull, g.mandible, model=model, threads=self.threads, **self._kw()
            )
        if isinstance(guess, str):
            guess = g.rest_pose
        else:
            guess = _guess(guess, len(np.atleast_2d(lengths)))
        return solve_fk(lengths, g.skull, g.mandible, guess, threads=self.threads, **self._kw())

    def _workspace(self) -> None:
        # Everything step() touches, allocated once, in the two flat arrays of one
        # kernel call (kernels.step_workspace). Built by the first step, since it holds
        # the network: a solver without one still solves with guess="rest". _F last:
        # it says the workspace is complete.
        if self._net is None:
            self._net = kernels.net_arrays(self.model)  # ModelMismatchError when none is bundled
        self._kernel = kernels.step_kernel()
        F, self._I, views = kernels.step_workspace(
            self._rest, self._skull, self._mandible, self._cfg, *self._net, True
        )
        self._L, self._state, self._out = views["L"], views["state"], views["out"]
        views["with_cond"][0] = 0.0  # StepResult has no cond: the lean solve skips it
        self._result = memoryview(self._out)  # Python floats at half the cost of .item()
        self._F = F

    def _lengths(self, lengths) -> np.ndarray:
        # Lengths of another type than the kernel's (_plain): checked, and copied into the
        # solver's own buffer. The caller holds the lock.
        refused = UsageError("lengths must be six numbers in metres", param="lengths")
        try:
            kind = np.asarray(lengths).dtype  # a masked array's: its data's
        except (TypeError, ValueError):  # a ragged list
            raise refused from None
        if kind.kind not in "iufO":  # not complex, bool, text, dates or records
            raise UsageError(
                f"lengths must be six real numbers in metres, got dtype {kind}", param="lengths"
            )
        if np.ma.isMaskedArray(lengths):  # a masked leg has no number: invalid_input
            try:
                lengths = np.ma.asarray(lengths, dtype=float).filled(np.nan)
            except (TypeError, ValueError, OverflowError):  # objects that are no numbers
                raise refused from None
        if np.shape(lengths) != (6,):  # never broadcast a scalar or a row of 5 to six legs
            raise UsageError(
                f"lengths must be one frame (6,) in metres, got shape {np.shape(lengths)}",
                param="lengths",
            )
        values = np.empty(6)  # not self._L: an element's __float__ may step this solver
        try:
            values[:] = lengths
        except (TypeError, ValueError, OverflowError):  # OverflowError: an int beyond float
            raise refused from None
        self._L[:] = values
        return self._L

    def _frame(self, lengths, pose) -> int:
        # One frame into pose, a _plain array; lengths go as they are when _plain, else
        # checked and copied. Returns the status code (the rest of the result is in
        # self._out). The caller holds the lock.
        if self._F is None:
            self._workspace()
        L = lengths if _plain(lengths) else self._lengths(lengths)
        self._call = (self._kernel, self._F, self._I) if L is lengths else None
        try:
            code = self._kernel(L, self._F, self._I, pose)
        except TypeError:  # a _plain array of another dimension: no signature matches
            code = kernels.BAD_SHAPE
        return code if code >= 0 else self._unfinished(code, lengths, L, pose)

    def _unfinished(self, code: int, lengths, L, pose) -> int:
        # After the lean kernel's call on L (lengths, or their checked copy): a frame it
        # left (RUNNING: nothing written) on the scalar kernel from the same start, or
        # BAD_SHAPE raised as the UsageError it is. The caller holds the lock.
        if code == kernels.RUNNING:
            if self._scalar_kernel is None:  # compiled here on a first run: fk.warm_up(step=True)
                self._scalar_kernel = kernels.step_kernel(scalar=True)
            code = self._scalar_kernel(L, self._F, self._I, pose)
        if code == kernels.BAD_SHAPE:
            self._lengths(lengths)  # raises for lengths of another shape
            raise _bad_out(pose)
        return code

    # step and step_into start with their common case written out: after a checked call
    # whose arrays were _plain (self._call), native float64 ndarrays go straight to the
    # kernel, and numba's dispatcher checks their dimensions, layout and writeability (it
    # raises TypeError for any other: the call then takes _frame, and the next one too).
    # The dtype is checked here: numba 0.68 keys its type cache on a fingerprint that
    # leaves out byte order, so once it has typed an unaligned float64 array it takes a
    # big-endian one for native (and an unaligned one is taken, as numba takes it: x86
    # and ARM64 load doubles at any address). The rest of _plain's checks cost 0.1 us of
    # a 2 us call; so does each Python call level this saves (0.05-0.1 us, measured). A
    # frame the kernel leaves goes to _unfinished (a code below 0).

    def step(self, lengths) -> StepResult:
        """Solve one frame: lengths (6,) metres -> StepResult (pose (6,) m/rad)."""
        pose = np.empty(6)
        self._lock.acquire()  # not `with`: 0.1 us less per call (measured), the same lock
        try:
            call = self._call
            if call is not None and type(lengths) is _NDARRAY and lengths.dtype is _F64:
                kernel, F, I = call  # noqa: E741 (F floats, I ints)
                try:
                    code = kernel(lengths, F, I, pose)
                except TypeError:  # lengths of another dtype, layout or dimension
                    code = self._frame(lengths, pose)
                else:
                    if code < 0:
                        code = self._unfinished(code, lengths, lengths, pose)
            else:
                code = self._frame(lengths, pose)
            iterations, residual = int(self._result[6]), self._result[7]
        finally:
            self._lock.release()
        return StepResult(pose, STATUSES[code], iterations, residual)

    def step_into(self, lengths, out: np.ndarray) -> int:
        """Solve one frame into ``out``; return its status code (an index into fk.STATUSES).

        The lower-level ``step`` for a control loop that must allocate nothing:
        the same solve, the pose written into the caller's array (by the kernel
        itself when ``out`` is a C-contiguous float64 array).

        Parameters
        ----------
        lengths : (6,) float, metres
        out : (6,) float array (or longer: the first six entries; or a list) --
            receives the pose, m/rad (NaN for invalid_input)

        Returns
        -------
        int
            The status code: 0 is converged (``fk.STATUSES[code]`` names it).
        """
        self._lock.acquire()  # as in step
        try:
            call = self._call
            if (
                call is not None
                and type(lengths) is _NDARRAY
                and type(out) is _NDARRAY
                and lengths.dtype is _F64
                and out.dtype is _F64
            ):
                kernel, F, I = call  # noqa: E741 (F floats, I ints)
                try:
                    code = kernel(lengths, F, I, out)
                except TypeError:  # lengths or out not the kernel's type: checked below
                    pass
                else:
                    return code if code >= 0 else self._unfinished(code, lengths, lengths, out)
            if _plain(out):
                return self._frame(lengths, out)
            if not _writable_floats(out):
                self._call = None
                raise _bad_out(out)
            pose = np.empty(6)  # not a buffer of the solver: out's __setitem__ may step it
            code = self._frame(lengths, pose)
            self._call = None  # out is not the kernel's: the next call checks it first
            try:
                out[:6] = pose
            except (TypeError, ValueError):
                raise _bad_out(out) from None
            return code
        finally:
            self._lock.release()

    def reset(self) -> None:
        """Forget the warm start: the next ``step`` starts from the network."""
        with self._lock:
            if self._F is not None:
                self._state[0] = 0.0
