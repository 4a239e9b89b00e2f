"""FKSolver: batch and frame-by-frame FK for a controller, checked against IK."""

import subprocess
import sys
import threading

import numpy as np
import pytest

import masticate_cli as mc
from masticate_cli.errors import GeometryError
from masticate_cli.formats.tables import read_pose_table
from masticate_cli.kinematics.fk import STATUSES
from masticate_cli.kinematics.geometry import parse_geometry
from masticate_cli.kinematics.legs import leg_lengths
from masticate_cli.resources import data_path, default_config_text


@pytest.fixture(scope="module")
def track(jaw):
    poses = read_pose_table(data_path("sample_tracks/chewing_truth.csv"))
    X = poses.pose[poses.mask][:300]
    return X, leg_lengths(X, jaw.skull, jaw.mandible)


@pytest.fixture(scope="module")
def solver():
    return mc.FKSolver()


def test_package_import_does_not_import_numba():
    code = "import sys, masticate_cli; assert 'numba' not in sys.modules; masticate_cli.FKSolver"
    subprocess.run([sys.executable, "-c", code], check=True)


@pytest.mark.parametrize("guess", ["nn", "rest", "previous"])
def test_solve_recovers_the_trajectory_for_every_guess(solver, track, guess):
    X, L = track
    r = solver.solve(L, guess=guess)
    assert r.converged.all()
    np.testing.assert_allclose(r.pose, X, atol=1e-12)


def test_solve_takes_an_array_guess(solver, track):
    X, L = track
    r = solver.solve(L, guess=X + 1e-3)
    assert r.converged.all() and np.abs(r.pose - X).max() < 1e-12


def test_step_follows_a_trajectory_warm_started(solver, track):
    X, L = track
    solver.reset()
    out = [solver.step(L[t]) for t in range(len(L))]
    assert all(o.status == "converged" for o in out)
    np.testing.assert_allclose(np.stack([o.pose for o in out]), X, atol=1e-12)
    # Warm start from the previous frame equals the batch 'previous' solve.
    batch = solver.solve(L, guess="previous")
    np.testing.assert_array_equal([o.iterations for o in out], batch.iterations)


def test_step_on_nan_is_invalid_input_and_keeps_its_warm_start(solver, track):
    _X, L = track
    solver.reset()
    a = solver.step(L[10])
    bad = solver.step(np.full(6, np.nan))
    assert bad.status == "invalid_input" and np.isnan(bad.pose).all() and bad.iterations == 0
    warm = solver.step(L[10])
    assert warm.converged and warm.iterations < a.iterations  # started at the solution


def test_step_on_unreachable_lengths_is_no_solution_then_recovers(solver, track, jaw):
    X, L = track
    solver.reset()
    solver.step(L[0])
    for bad in (np.full(6, 0.05), 10 * jaw.rest_lengths(), np.zeros(6)):
        r = solver.step(bad)
        assert r.status == "no_solution"
        assert r.iterations < 25  # the cap is 50
        ok = solver.step(L[1])
        assert ok.converged and np.abs(ok.pose - X[1]).max() < 1e-12


def test_step_uses_the_network_after_a_jump(track, jaw):
    X, L = track
    far = X[0] + np.r_[0, 0, -0.0005, 0, np.deg2rad(0.5), 0]  # legs move < 2 mm
    L_far = leg_lengths(far[None], jaw.skull, jaw.mandible)[0]
    small = mc.FKSolver(geometry=jaw)
    tiny_jump = mc.FKSolver(
        geometry=parse_geometry(default_config_text() + "\n[solver]\nwarm_start_jump_mm = 0.01\n")
    )
    first = small.step(L[0])
    tiny_jump.step(L[0])  # both solvers start from the same frame
    via_net = tiny_jump.step(L_far)
    via_warm = small.step(L_far)
    from_net = mc.FKSolver(geometry=jaw).step(L_far)  # a first call: the network starts it
    from_warm = small.solve(L_far[None], guess=first.pose)
    np.testing.assert_array_equal(via_net.pose, from_net.pose)
    np.testing.assert_array_equal(via_warm.pose, from_warm.pose[0])
    assert via_net.iterations == from_net.iterations
    assert via_warm.iterations == from_warm.iterations[0]
    assert not np.array_equal(via_net.pose, via_warm.pose)  # two different starts


def test_step_and_solve_from_the_same_start_agree_bit_for_bit(jaw):
    # step's lean solve and the batch's lanes (and the scalar kernel under both) write
    # their multiply-adds out alike: from the same start, the same numbers. Each frame
    # is a second step after a reset, started from the first step's pose (its legs
    # move less than the jump that would restart the network).
    from masticate_cli.kinematics.workspace import sample_poses

    rng = np.random.default_rng(5)
    X = sample_poses(jaw, 1500, rng)
    X2 = X + rng.normal(0, 1, X.shape) * np.r_[2e-4, 2e-4, 2e-4, 3e-3, 3e-3, 3e-3]
    L, L2 = (leg_lengths(p, jaw.skull, jaw.mandible) for p in (X, X2))
    near = np.abs(L2 - L).max(axis=1) < jaw.warm_start_jump_m
    L, L2 = L[near], L2[near]
    solver = mc.FKSolver(geometry=jaw)
    first, warm = np.empty((len(L), 6)), np.empty((len(L), 6))
    its, res = np.empty(len(L), int), np.empty(len(L))
    for t in range(len(L)):
        solver.reset()
        first[t] = solver.step(L[t]).pose
        r = solver.step(L2[t])
        assert r.converged
        warm[t], its[t], res[t] = r.pose, r.iterations, r.residual
    batch = solver.solve(L2, guess=first)
    assert len(L) > 1000
    np.testing.assert_array_equal(batch.pose, warm)
    np.testing.assert_array_equal(batch.iterations, its)
    np.testing.assert_array_equal(batch.residual, res)


def test_warm_start_jump_config_is_validated():
    for bad in ("-1", "0", '"far"', "nan"):
        with pytest.raises(GeometryError, match="warm_start_jump_mm"):
            parse_geometry(default_config_text() + f"\n[solver]\nwarm_start_jump_mm = {bad}\n")
    with pytest.raises(GeometryError, match="unknown key"):
        parse_geometry(default_config_text() + "\n[solver]\njump = 1\n")


def test_solver_settings_are_validated():
    with pytest.raises(ValueError, match="order"):
        mc.FKSolver(order=9)
    with pytest.raises(ValueError, match="threads"):
        mc.FKSolver(threads=0)
    with pytest.raises(ValueError, match="guess"):
        mc.FKSolver().solve(np.zeros((1, 6)), guess="best")


def test_step_into_writes_the_pose_step_returns(jaw, track):
    X, L = track
    a, b = mc.FKSolver(geometry=jaw), mc.FKSolver(geometry=jaw)
    out = np.full(6, -1.0)
    for t in range(20):
        code = b.step_into(L[t], out)
        r = a.step(L[t])
        assert STATUSES[code] == r.status == "converged"
        np.testing.assert_array_equal(out, r.pose)
    np.testing.assert_allclose(out, X[19], atol=1e-12)
    assert STATUSES[b.step_into(np.full(6, np.nan), out)] == "invalid_input"
    assert np.isnan(out).all()


def test_step_takes_lengths_and_out_of_any_real_type_and_compiles_nothing_more(jaw, track):
    # The kernel takes C-contiguous float64 arrays as they are; anything else is
    # checked and copied, and never compiles a second kernel for its type.
    from masticate_cli.errors import UsageError
    from masticate_cli.kinematics import kernels

    _, L = track
    read_only = L[3].copy()
    read_only.setflags(write=False)
    kinds = {
        "list": list(L[3]),
        "read-only": read_only,
        "strided": np.repeat(L[3], 2)[::2],
        "tuple": tuple(L[3]),
    }
    ref = mc.FKSolver(geometry=jaw).step(L[3])
    for name, lengths in kinds.items():
        r = mc.FKSolver(geometry=jaw).step(lengths)
        assert r.status == "converged", name
        np.testing.assert_array_equal(r.pose, ref.pose, err_msg=name)
    single = L[3].astype(np.float32)  # its own numbers, as float64
    r = mc.FKSolver(geometry=jaw).step(single)
    np.testing.assert_array_equal(r.pose, mc.FKSolver(geometry=jaw).step(single.astype(float)).pose)
    solver = mc.FKSolver(geometry=jaw)
    for out in (np.empty(6, dtype=np.float32), [0.0] * 6, np.empty(12)[::2], np.empty(8)):
        solver.reset()  # each from the network, as ref
        assert solver.step_into(L[3], out) == 0
        np.testing.assert_array_equal(np.asarray(out)[:6], ref.pose.astype(np.asarray(out).dtype))
    read_only_out = np.empty(6)
    read_only_out.setflags(write=False)
    bad_outs = (np.empty(5), [0.0] * 5, np.empty((6, 1)), np.zeros(6, dtype=int),
                np.zeros(6, dtype=bool), read_only_out, (0.0,) * 6)  # fmt: skip
    for bad in bad_outs:
        with pytest.raises(UsageError, match=r"^out must be a writeable float array of 6"):
            solver.step_into(L[3], bad)
    # Lengths that are not numbers are refused; a masked leg is no number.
    for bad in ([str(v) for v in L[3]], np.zeros(6, dtype="datetime64[ns]")):
        with pytest.raises(UsageError, match=r"^lengths must be six real numbers"):
            solver.step(bad)
    masked = np.ma.masked_array(L[3], mask=[0, 0, 1, 0, 0, 0])
    assert solver.step(masked).status == "invalid_input"
    # Masked arrays of what a plain array may not hold are refused alike (a masked
    # complex array lost its imaginary part; masked dates were solved as metres), and
    # a ragged list or masked text is a UsageError, not numpy's ValueError.
    for values in (L[3] + 1j, np.ones(6, dtype=bool), np.zeros(6, dtype="datetime64[ns]")):
        with pytest.raises(UsageError, match=r"^lengths must be six real numbers"):
            solver.step(np.ma.masked_array(values, mask=[0, 0, 1, 0, 0, 0]))
    words = np.ma.masked_array(np.array(["x"] * 6, dtype=object), mask=[1] + [0] * 5)
    for bad in ([*L[3][:5], [0.1, 0.2]], np.ma.masked_array(["a"] * 6, mask=[0] * 6), words):
        with pytest.raises(UsageError, match=r"^lengths must be six"):
            solver.step(bad)
    assert len(kernels.step_packed.signatures) == 1


def test_step_passes_float64_arrays_to_the_kernel_unchecked(jaw, track, monkeypatch):
    # The fast path: C-contiguous float64 lengths and out reach the kernel as they are.
    X, L = track
    solver = mc.FKSolver(geometry=jaw)
    out = np.empty(6)
    solver.step_into(L[0], out)  # builds the workspace

    def no_copy(lengths):
        raise AssertionError("lengths were copied")

    monkeypatch.setattr(solver, "_lengths", no_copy)
    for t in range(1, 20):
        assert solver.step_into(np.ascontiguousarray(L[t]), out) == 0
        np.testing.assert_allclose(out, X[t], atol=1e-12)
    assert solver.step(np.ascontiguousarray(L[20])).converged


def test_step_into_checks_again_an_out_changed_since_it_passed(jaw, track):
    # The fast path trusts an out only as far as numba's type check: made read-only
    # after a fast call it is refused, writeable again it is taken again.
    from masticate_cli.errors import UsageError

    X, L = track
    solver, out = mc.FKSolver(geometry=jaw), np.empty(6)
    assert solver.step_into(L[0], out) == 0
    out.setflags(write=False)
    with pytest.raises(UsageError, match=r"^out must be a writeable float array of 6"):
        solver.step_into(L[1], out)
    out.setflags(write=True)
    assert solver.step_into(L[1], out) == 0
    np.testing.assert_allclose(out, X[1], atol=1e-12)


def _unaligned(values):
    # A float64 array one byte off the alignment numpy gives (as a packed record's field).
    a = np.frombuffer(bytearray(8 * 6 + 1), dtype=np.float64, offset=1, count=6)
    a[:] = values
    return a


def _read_only(values):
    a = np.array(values, dtype=np.float64)
    a.setflags(write=False)
    return a


LENGTH_KINDS = {
    "float32": lambda v: v.astype(np.float32),
    "strided": lambda v: np.repeat(v, 2)[::2],
    "read-only": _read_only,
    "unaligned": _unaligned,
    "big-endian": lambda v: v.astype(">f8"),
    "list": list,
}
OUT_KINDS = {
    "float64": lambda: np.empty(6),
    "float32": lambda: np.empty(6, dtype=np.float32),
    "strided": lambda: np.empty(12)[::2],
    "unaligned": lambda: _unaligned(np.zeros(6)),
    "big-endian": lambda: np.zeros(6, dtype=">f8"),
    "list": lambda: [0.0] * 6,
}


def test_every_kind_of_lengths_and_out_after_a_fast_call(jaw, track):
    # A call of plain arrays arms the fast path (ndarrays to the kernel unchecked in
    # Python; numba's dispatcher refuses what it cannot take); then each kind of
    # lengths and out in turn gives the pose and iterations of a solver fed plain
    # float64 copies of the same numbers, and the plain call after it still does
    # (the warm start intact). Frames from 200: the first 125 are a hold, whose equal
    # lengths would hide a stale pose.
    X, L = track
    mixed, plain, plain_out = mc.FKSolver(geometry=jaw), mc.FKSolver(geometry=jaw), np.empty(6)
    combos = [(a, b) for a in LENGTH_KINDS for b in OUT_KINDS]
    for k, (lengths_kind, out_kind) in enumerate(combos):
        t = 200 + (2 * k) % 98
        assert mixed.step_into(np.ascontiguousarray(L[t]), plain_out) == 0
        assert plain.step(L[t].copy()).converged
        assert mixed._call is not None  # armed: the next call tries the kernel first
        lengths, out = LENGTH_KINDS[lengths_kind](L[t + 1]), OUT_KINDS[out_kind]()
        code = mixed.step_into(lengths, out)
        ref = plain.step(np.array(lengths, dtype=np.float64))
        name = f"{lengths_kind} lengths, {out_kind} out"
        assert STATUSES[code] == ref.status == "converged", name
        got = np.asarray(out)[:6]
        np.testing.assert_array_equal(got, ref.pose.astype(got.dtype), err_msg=name)
        np.testing.assert_allclose(got.astype(float), X[t + 1], atol=1e-6, err_msg=name)
    for k, lengths_kind in enumerate(LENGTH_KINDS):  # the same for step
        t = 200 + (2 * k) % 98
        mixed.step(np.ascontiguousarray(L[t]))
        plain.step(L[t].copy())
        lengths = LENGTH_KINDS[lengths_kind](L[t + 1])
        got, ref = mixed.step(lengths), plain.step(np.array(lengths, dtype=np.float64))
        assert got.converged and got.iterations == ref.iterations, lengths_kind
        np.testing.assert_array_equal(got.pose, ref.pose, err_msg=lengths_kind)


def test_big_endian_arrays_after_an_unaligned_one_are_converted():
    # numba 0.68's type cache takes a big-endian float64 array for a native one once it
    # has typed an unaligned float64 array (its fingerprint leaves out byte order), so
    # the fast path checks the dtype itself. A fresh process: the cache is per process.
    code = """
import numpy as np, masticate_cli as mc
from masticate_cli.formats.tables import read_pose_table
from masticate_cli.kinematics.legs import leg_lengths
from masticate_cli.resources import data_path
g = mc.load_geometry()
X = read_pose_table(data_path("sample_tracks/chewing_truth.csv")).pose[200:210]
L = leg_lengths(X, g.skull, g.mandible)
s = mc.FKSolver(g)
s.step(L[0])
u = np.frombuffer(bytearray(49), dtype=np.float64, offset=1, count=6)
u[:] = L[1]
assert s.step(u).converged
s.step(L[2])
r = s.step(L[3].astype(">f8"))
assert r.converged and np.abs(r.pose - X[3]).max() < 1e-12, (r.status, r.pose - X[3])
out = np.zeros(6, dtype=">f8")
assert s.step_into(L[4], out) == 0 and np.abs(out - X[4]).max() < 1e-12, out - X[4]
print("ok")
"""
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert r.returncode == 0 and r.stdout.strip() == "ok", r.stderr[-2000:]


def test_a_call_made_while_converting_the_lengths_or_writing_out_does_not_mix_frames(jaw, track):
    # Lengths whose __float__, or an out whose __setitem__, steps the same solver: the
    # inner call runs first, and the outer one still solves and returns its own frame
    # (before, the inner call wrote into the buffers the outer one was filling or
    # copying from: a converged pose of other lengths).
    X, L = track
    solver = mc.FKSolver(geometry=jaw)

    class Leg(float):
        def __float__(self):
            solver.step(L[240])
            return float.__float__(self)

    r = solver.step([Leg(v) if i == 3 else v for i, v in enumerate(L[212])])
    assert r.converged
    np.testing.assert_allclose(r.pose, X[212], atol=1e-12)

    class Out(np.ndarray):
        def __setitem__(self, key, value):
            solver.step_into(L[240], np.empty(6, dtype=np.float32))
            super().__setitem__(key, value)

    out = np.zeros(6).view(Out)
    assert solver.step_into(L[213], out) == 0
    np.testing.assert_allclose(np.asarray(out), X[213], atol=1e-12)


def test_lengths_whose_conversion_steps_the_same_solver_do_not_hang_it(jaw, track):
    # An object whose __array__ calls step on the solver converting it: the solver's
    # lock is re-entrant, so the inner call runs to its end, then the outer one.
    X, L = track
    solver = mc.FKSolver(geometry=jaw)
    inner = []

    class Sneaky:
        def __array__(self, dtype=None, copy=None):
            inner.append(solver.step(L[0]).status)
            return np.asarray(L[1], dtype=dtype)

    result = []
    worker = threading.Thread(target=lambda: result.append(solver.step(Sneaky())), daemon=True)
    worker.start()
    worker.join(timeout=60)
    assert not worker.is_alive(), "step hung on lengths that step the same solver"
    # numpy converts it more than once (shape, dtype, values): each inner call solves
    assert inner and set(inner) == {"converged"} and result[0].converged
    np.testing.assert_allclose(result[0].pose, X[1], atol=1e-12)


def test_first_steps_of_two_solvers_at_once_both_solve(tmp_path):
    # In a fresh process both threads reach kernels.step_kernel together: one loads
    # the kernel, the other waits for it (before the lock, the other raised and its
    # solver stayed broken).
    code = """
import threading, numpy as np, masticate_cli as mc
from masticate_cli.kinematics.legs import leg_lengths
g = mc.load_geometry()
L = leg_lengths(g.rest_pose[None], g.skull, g.mandible)[0]
solvers = [mc.FKSolver(g), mc.FKSolver(g)]
barrier, out = threading.Barrier(2), []
def first(s):
    barrier.wait()
    out.append(s.step(L).status)
    out.append(s.step(L).status)
threads = [threading.Thread(target=first, args=(s,)) for s in solvers]
for t in threads: t.start()
for t in threads: t.join()
print(sorted(out))
"""
    for _ in range(3):
        r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
        assert r.returncode == 0, r.stderr
        assert r.stdout.strip() == str(["converged"] * 4)


def test_one_solver_shared_by_two_threads_gives_each_call_its_own_frame(jaw, track):
    # Before the lock, 9-11 of 6000 such calls returned another frame's pose marked
    # converged. Switching threads every microsecond makes the interleaving dense.
    import sys
    import threading

    X, L = track
    solver = mc.FKSolver(geometry=jaw)
    errors = []

    def stream(frames):
        for t in frames:
            r = solver.step(L[t])
            if r.status != "converged" or np.abs(r.pose - X[t]).max() > 1e-9:
                errors.append((t, r.status))
            out = np.empty(6)
            code = solver.step_into(L[t], out)
            if code != 0 or np.abs(out - X[t]).max() > 1e-9:
                errors.append((t, code))

    frames = np.arange(len(L))
    interval = sys.getswitchinterval()
    sys.setswitchinterval(1e-6)
    try:
        threads = [threading.Thread(target=stream, args=(f,)) for f in (frames, frames[::-1])]
        for th in threads:
            th.start()
        for th in threads:
            th.join()
    finally:
        sys.setswitchinterval(interval)
    assert errors == []
