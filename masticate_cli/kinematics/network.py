"""The initial-guess network: leg lengths -> pose (paper, Section 2.2.2.1).

A multi-layer perceptron: 6 inputs, hidden layers of logistic-sigmoid neurons
(the paper's 15 and 20), 6 linear outputs, with standardised inputs and
outputs. Trained by Levenberg-Marquardt as in the paper (scipy's MINPACK
``least_squares(method="lm")`` with the network's analytic Jacobian), or by
scikit-learn's MLPRegressor (L-BFGS).

Model files are plain ``.npz`` (arrays only, loaded with allow_pickle=False)
with a JSON metadata string: architecture, scalers, workspace, training
settings, held-out accuracy, the geometry fingerprint and a sha256 of the
weights, so a model for another geometry, a truncated file or a hand-edited
one is refused.
"""

from __future__ import annotations

import hashlib
import itertools
import json
import time
import warnings
import zipfile
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from scipy.optimize import least_squares
from scipy.special import expit

from .. import __version__
from ..columns import MM_PER_M
from ..errors import BadDataError, ModelMismatchError, UsageError
from ..outputs import atomic_write
from ..resources import default_model_path
from .geometry import Geometry
from .workspace import training_samples, workspace_spec

FORMAT = "mastic-mlp-1"
ALGORITHMS = ("lm", "lm-normal", "lbfgs")
HELD_OUT_FRACTION = 0.2
# What `mastic train` does with no option, and what made the bundled default model:
# chosen by the mean TOH iterations it buys on the bundled tracks (docs/validation.md).
DEFAULT_SETTINGS = {"samples": 4000, "hidden": (30, 30), "algorithm": "lm-normal", "max_nfev": 150}
# The paper's network (Section 2.2.2.1): 15 and 20 sigmoid neurons, 500 samples,
# Levenberg-Marquardt; `mastic train --paper`, and the bundled paper model.
# Ranges of the training options: beyond them a run would not fit in memory or time.
MAX_SAMPLES, MAX_NFEV, MAX_LAYERS, MAX_WIDTH = 200_000, 100_000, 8, 1000
MAX_LM_JACOBIAN_GB = 2.0
PAPER_SETTINGS = {"samples": 500, "hidden": (15, 20), "algorithm": "lm", "max_nfev": 400}


@dataclass
class MLP:
    """Weights ``W[l]`` (n_in, n_out) and biases ``b[l]``, plus the scalers (SI units)."""

    W: list[np.ndarray]
    b: list[np.ndarray]
    x_mean: np.ndarray
    x_scale: np.ndarray
    y_mean: np.ndarray
    y_scale: np.ndarray
    meta: dict

    @property
    def hidden(self) -> tuple[int, ...]:
        """Return the width of each hidden layer, input side first."""
        return tuple(w.shape[1] for w in self.W[:-1])

    def forward(self, z: np.ndarray) -> np.ndarray:
        """Standardised inputs (N, 6) -> standardised outputs (N, 6)."""
        a = z
        for W, b in zip(self.W[:-1], self.b[:-1], strict=True):
            a = expit(a @ W + b)
        return a @ self.W[-1] + self.b[-1]

    def predict(self, lengths: np.ndarray) -> np.ndarray:
        """Predict first guesses: lengths (T, 6) metres -> poses (T, 6) m/rad; NaN rows stay NaN."""
        z = (np.atleast_2d(lengths) - self.x_mean) / self.x_scale
        return self.forward(z) * self.y_scale + self.y_mean

    def describe(self) -> dict:
        """Return what a report shows of the model: format, layers, training, geometry, path."""
        keys = ("format", "hidden", "algorithm", "geometry", "held_out", "training", "path")
        return {k: self.meta.get(k) for k in keys}


# ---------------------------------------------------------------- parameters


def _shapes(hidden) -> list[tuple[int, int]]:
    sizes = [6, *hidden, 6]
    return list(itertools.pairwise(sizes))


def _unpack(theta: np.ndarray, hidden):
    W, b, k = [], [], 0
    for n_in, n_out in _shapes(hidden):
        W.append(theta[k : k + n_in * n_out].reshape(n_in, n_out))
        k += n_in * n_out
        b.append(theta[k : k + n_out])
        k += n_out
    return W, b


def _pack(W, b) -> np.ndarray:
    return np.concatenate(
        [p for pair in zip(W, b, strict=True) for p in (pair[0].ravel(), pair[1])]
    )


def _init(hidden, rng) -> np.ndarray:
    # Glorot-uniform weights, zero biases.
    W, b = [], []
    for n_in, n_out in _shapes(hidden):
        lim = np.sqrt(6.0 / (n_in + n_out))
        W.append(rng.uniform(-lim, lim, size=(n_in, n_out)))
        b.append(np.zeros(n_out))
    return _pack(W, b)


def residuals_and_jacobian(theta, z, y, hidden, *, out: np.ndarray | None = None):
    """Residuals (N*6,) of the network on standardised data, and d residual / d theta.

    Backpropagation, one output at a time (6 passes, vectorised over samples).
    ``out``, a float array of at least N*6*n_theta elements, receives the
    Jacobian instead of a new array: fresh large arrays cost more in page
    faults than the arithmetic on them.
    """
    W, b = _unpack(theta, hidden)
    acts = [z]
    for Wl, bl in zip(W[:-1], b[:-1], strict=True):
        acts.append(expit(acts[-1] @ Wl + bl))
    out_std = acts[-1] @ W[-1] + b[-1]
    N, n_out = out_std.shape
    if out is None:
        jac = np.zeros((N, n_out, theta.size))
    else:
        jac = out.reshape(-1)[: N * n_out * theta.size].reshape(N, n_out, theta.size)
        jac[:] = 0.0
    offsets = np.cumsum([0] + [n_in * n_o + n_o for n_in, n_o in _shapes(hidden)])
    for k in range(n_out):
        delta = np.zeros((N, n_out))
        delta[:, k] = 1.0
        for layer in range(len(W) - 1, -1, -1):
            a_in = acts[layer]
            n_in, n_o = W[layer].shape
            o = offsets[layer]
            jac[:, k, o : o + n_in * n_o] = (a_in[:, :, None] * delta[:, None, :]).reshape(N, -1)
            jac[:, k, o + n_in * n_o : o + n_in * n_o + n_o] = delta
            if layer:
                delta = (delta @ W[layer].T) * a_in * (1 - a_in)
    return (out_std - y).ravel(), jac.reshape(N * n_out, theta.size)


# ---------------------------------------------------------------- training


def fit_lm(z, y, hidden, *, seed=0, max_nfev=400, progress: Callable | None = None):
    """Levenberg-Marquardt on the weights (scipy MINPACK lmder, analytic Jacobian)."""
    rng = np.random.default_rng(seed)
    theta0 = _init(hidden, rng)
    calls = {"n": 0}

    def fun(theta):
        r = residuals_and_jacobian(theta, z, y, hidden)[0]
        calls["n"] += 1
        if progress is not None and calls["n"] % 10 == 0:
            progress(calls["n"], max_nfev, float(np.mean(r**2)))
        return r

    def jac(theta):
        return residuals_and_jacobian(theta, z, y, hidden)[1]

    sol = least_squares(
        fun, theta0, jac=jac, method="lm", max_nfev=max_nfev, xtol=1e-12, ftol=1e-12, gtol=1e-12
    )
    W, b = _unpack(sol.x, hidden)
    return (
        W,
        b,
        {
            "nfev": int(sol.nfev),
            "status": int(sol.status),
            "message": sol.message,
            "train_mse_std": float(np.mean(sol.fun**2)),
        },
    )


def _forward_theta(theta, z, hidden) -> np.ndarray:
    """Evaluate the network's standardised outputs (N, 6) for packed weights ``theta``."""
    W, b = _unpack(theta, hidden)
    a = z
    for Wl, bl in zip(W[:-1], b[:-1], strict=True):
        a = expit(a @ Wl + bl)
    return a @ W[-1] + b[-1]


def normal_equations(theta, z, y, hidden, *, chunk: int = 250, buffer=None):
    """J^T J (P, P), J^T r (P,) and the sum of squared residuals, over all samples.

    Accumulated over chunks of samples, so the (N*6, P) Jacobian never exists at
    once; ``buffer`` (chunk*6*P floats) is reused between calls.
    """
    P = theta.size
    if buffer is None:
        buffer = np.empty(chunk * 6 * P)
    JTJ, g, sse = np.zeros((P, P)), np.zeros(P), 0.0
    for s in range(0, len(z), chunk):  # chunks of samples, each one vectorised
        r, J = residuals_and_jacobian(theta, z[s : s + chunk], y[s : s + chunk], hidden, out=buffer)
        JTJ += J.T @ J
        g += J.T @ r
        sse += float(r @ r)
    return JTJ, g, sse


def fit_lm_normal(
    z,
    y,
    hidden,
    *,
    seed=0,
    max_iter=200,
    mu=1e-3,
    progress: Callable | None = None,
):
    """Levenberg-Marquardt on the normal equations, as MATLAB's trainlm does it.

    Per iteration: J^T J and J^T r once, then (J^T J + mu I) d = J^T r solved by
    Cholesky, mu divided by 10 after a step that lowers the error and multiplied
    by 10 (and the step retried) after one that does not. Stops after
    ``max_iter`` iterations, or when mu exceeds 1e10 (no step lowers the error).
    Cost per iteration ~ 6 N P^2 flops for N samples and P weights, a fraction
    of MINPACK's QR of the full Jacobian, so more samples and wider layers fit
    in the same time.
    """
    from threadpoolctl import threadpool_limits

    rng = np.random.default_rng(seed)
    theta = _init(hidden, rng)
    # One BLAS thread: on matrices this size a threaded Cholesky lost 16x to thread
    # synchronisation on a busy 2-core machine (measured), and gains little on an idle one.
    with threadpool_limits(limits=1, user_api="blas"):
        theta, info = _lm_iterations(theta, z, y, hidden, max_iter, mu, progress)
    W, b = _unpack(theta, hidden)
    return W, b, info


def _lm_iterations(theta, z, y, hidden, max_iter, mu, progress):
    from scipy.linalg import LinAlgError, cho_factor, cho_solve

    buffer = np.empty(250 * 6 * theta.size)
    eye = np.eye(theta.size)
    iterations, status = 0, "max_iter"
    for iterations in range(1, max_iter + 1):
        JTJ, g, sse = normal_equations(theta, z, y, hidden, buffer=buffer)
        while True:
            try:
                step = cho_solve(cho_factor(JTJ + mu * eye, check_finite=False), g)
            except LinAlgError:
                step = None
            if step is not None:
                trial = theta - step
                r = _forward_theta(trial, z, hidden) - y
                if float(np.sum(r**2)) < sse:
                    theta, mu = trial, max(mu / 10, 1e-20)
                    break
            mu *= 10
            if mu > 1e10:
                break
        if progress is not None:
            progress(iterations, max_iter, sse / y.size)
        if mu > 1e10:
            status = "mu_max"
            break
    r = _forward_theta(theta, z, hidden) - y
    info = {
        "iterations": iterations,
        "status": status,
        "mu": mu,
        "train_mse_std": float(np.mean(r**2)),
    }
    return theta, info


def fit_lbfgs(z, y, hidden, *, seed=0, max_iter=3000):
    """scikit-learn's MLPRegressor (logistic, L-BFGS); its weights copied out."""
    from sklearn.exceptions import ConvergenceWarning
    from sklearn.neural_network import MLPRegressor

    reg = MLPRegressor(
        hidden_layer_sizes=tuple(hidden),
        activation="logistic",
        solver="lbfgs",
        alpha=0.0,
        max_iter=max_iter,
        tol=1e-12,
        random_state=seed,
    )
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always", ConvergenceWarning)
        reg.fit(z, y)
    info = {
        "n_iter": int(reg.n_iter_),
        "train_mse_std": float(2 * reg.loss_),
        "converged": not any(issubclass(w.category, ConvergenceWarning) for w in caught),
    }
    return list(reg.coefs_), list(reg.intercepts_), info


def pose_errors(pred: np.ndarray, truth: np.ndarray) -> dict:
    """Summarise pose errors: median, 95th percentile and max, by position and angle.

    Parameters
    ----------
    pred, truth : (N, 6) float, m/rad

    Returns
    -------
    dict
        ``position_mm`` (Euclidean distance of the IPs, mm) and ``angle_deg``
        (largest of the three angle differences, degrees), each with
        ``median``, ``p95`` and ``max``.
    """
    pos = np.linalg.norm(pred[:, :3] - truth[:, :3], axis=1) * MM_PER_M
    ang = np.rad2deg(np.abs(pred[:, 3:] - truth[:, 3:]).max(1))
    stats = {}
    for name, e in (("position_mm", pos), ("angle_deg", ang)):
        stats[name] = {
            "median": float(np.median(e)),
            "p95": float(np.percentile(e, 95)),
            "max": float(e.max()),
        }
    return stats


def training_settings(*, paper: bool = False, **given) -> dict:
    """Merge the settings of a training run: the defaults (or the paper's), then those given.

    ``given`` holds samples, hidden, algorithm, max_nfev; None means not given.
    With ``paper`` those four are the paper's, and giving any of them is a
    usage error (the result would not be the paper's network).
    """
    given = {k: v for k, v in given.items() if v is not None}
    unknown = set(given) - set(DEFAULT_SETTINGS)
    if unknown:
        raise TypeError(f"unknown training settings: {sorted(unknown)}")
    if paper:
        clash = [k for k in PAPER_SETTINGS if k in given]
        if clash:
            raise UsageError(
                f"paper fixes {', '.join(clash)} (the paper's network: 15,20 hidden, "
                "500 samples, lm): give one or the other",
                param=("paper", *clash),
            )
        return dict(PAPER_SETTINGS)
    return {**DEFAULT_SETTINGS, **given}


def check_training(*, samples: int, seed: int, algorithm: str, hidden, max_nfev: int) -> tuple:
    """Check the training settings' ranges, before any file is read.

    Parameters
    ----------
    samples, seed, algorithm, hidden, max_nfev
        As ``train``.

    Returns
    -------
    tuple of int
        The hidden layer sizes.

    Raises
    ------
    UsageError
        Naming the setting out of range, or an ``lm`` fit whose Jacobian would not fit
        in ``MAX_LM_JACOBIAN_GB``.
    """
    if algorithm not in ALGORITHMS:
        raise UsageError(
            f"algorithm must be one of {', '.join(ALGORITHMS)}, got {algorithm!r}",
            param="algorithm",
        )
    if not 20 <= samples <= MAX_SAMPLES:
        raise UsageError(f"samples must be in 20..{MAX_SAMPLES}, got {samples}", param="samples")
    if not 0 <= seed < 2**63:
        raise UsageError(f"seed must be a non-negative integer, got {seed}", param="seed")
    if not 1 <= max_nfev <= MAX_NFEV:
        raise UsageError(f"max_nfev must be in 1..{MAX_NFEV}, got {max_nfev}", param="max_nfev")
    hidden = tuple(int(h) for h in hidden)
    if not hidden or len(hidden) > MAX_LAYERS or any(not 1 <= h <= MAX_WIDTH for h in hidden):
        raise UsageError(
            f"hidden must be 1 to {MAX_LAYERS} layer sizes in 1..{MAX_WIDTH}, got {hidden}",
            param="hidden",
        )
    n_params = sum(n_in * n_out + n_out for n_in, n_out in _shapes(hidden))
    jac_gb = samples * 6 * n_params * 8 / 1e9  # MINPACK's lm holds the whole Jacobian
    if algorithm == "lm" and jac_gb > MAX_LM_JACOBIAN_GB:
        raise UsageError(
            f"algorithm lm with {samples} samples and hidden {hidden} needs a "
            f"{jac_gb:.3g} GB Jacobian (at most {MAX_LM_JACOBIAN_GB:g}); use lm-normal",
            param="algorithm",
        )
    return hidden


def train(
    geometry: Geometry,
    *,
    samples: int = DEFAULT_SETTINGS["samples"],
    seed: int = 0,
    algorithm: str = DEFAULT_SETTINGS["algorithm"],
    hidden=DEFAULT_SETTINGS["hidden"],
    max_nfev: int = DEFAULT_SETTINGS["max_nfev"],
    progress: Callable | None = None,
) -> MLP:
    """Sample the workspace, train the network, measure it on a held-out set.

    Parameters
    ----------
    geometry : the platform; poses are drawn in its workspace, lengths by IK
    samples : workspace samples, 20 % of them held out
    seed : sampling and initial weights (non-negative)
    algorithm : "lm" (MINPACK), "lm-normal" (trainlm-style, normal equations), "lbfgs"
    hidden : hidden layer sizes
    max_nfev : lm: cap on MINPACK's evaluations; lm-normal: cap on iterations
    progress : called as progress(done, total, train_mse) during LM training
    """
    hidden = check_training(
        samples=samples, seed=seed, algorithm=algorithm, hidden=hidden, max_nfev=max_nfev
    )
    t0 = time.perf_counter()
    poses, lengths, dropped = training_samples(geometry, samples, seed=seed)
    n_test = max(round(float(HELD_OUT_FRACTION * samples)), 1)
    train_x, test_x = lengths[:-n_test], lengths[-n_test:]
    train_y, test_y = poses[:-n_test], poses[-n_test:]
    x_mean, x_scale = train_x.mean(0), train_x.std(0)
    y_mean, y_scale = train_y.mean(0), train_y.std(0)
    x_scale = np.where(x_scale > 0, x_scale, 1.0)
    y_scale = np.where(y_scale > 0, y_scale, 1.0)
    z, y = (train_x - x_mean) / x_scale, (train_y - y_mean) / y_scale
    if algorithm == "lm":
        W, b, info = fit_lm(z, y, hidden, seed=seed, max_nfev=max_nfev, progress=progress)
    elif algorithm == "lm-normal":
        W, b, info = fit_lm_normal(z, y, hidden, seed=seed, max_iter=max_nfev, progress=progress)
    else:
        W, b, info = fit_lbfgs(z, y, hidden, seed=seed)
    net = MLP(W, b, x_mean, x_scale, y_mean, y_scale, {})
    held_out = pose_errors(net.predict(test_x), test_y)
    net.meta = {
        "format": FORMAT,
        "tool_version": __version__,
        "hidden": list(hidden),
        "activation": "logistic",
        "output": "linear",
        "algorithm": algorithm,
        "geometry": {
            "name": geometry.name,
            "fingerprint": geometry.fingerprint,
            "path": geometry.path,
        },
        "workspace": workspace_spec(geometry),
        "training": {
            "samples": samples,
            "train": len(train_x),
            "held_out": n_test,
            "seed": seed,
            "dropped": dropped,
            "max_nfev": max_nfev,
            "fit_time_s": time.perf_counter() - t0,
            **info,
        },
        "held_out": held_out,
        "units": {"inputs": "leg lengths, m", "outputs": "x, y, z (m), gamma, beta, alpha (rad)"},
    }
    return net


# ---------------------------------------------------------------- model files


def _arrays(net: MLP) -> dict[str, np.ndarray]:
    arrays = {
        "x_mean": net.x_mean,
        "x_scale": net.x_scale,
        "y_mean": net.y_mean,
        "y_scale": net.y_scale,
    }
    for i, (W, b) in enumerate(zip(net.W, net.b, strict=True)):
        arrays[f"W{i}"], arrays[f"b{i}"] = W, b
    return arrays


def _digest(arrays: dict[str, np.ndarray]) -> str:
    h = hashlib.sha256()
    for key in sorted(arrays):
        h.update(key.encode())
        h.update(np.ascontiguousarray(arrays[key], dtype="<f8").tobytes())
    return h.hexdigest()


def save_model(net: MLP, path: str | Path) -> Path:
    """Write a network as a plain .npz (arrays and JSON metadata, no pickle), atomically.

    Parameters
    ----------
    net : MLP
        The trained network.
    path : str or Path
        Must end in ``.npz`` (UsageError otherwise).

    Returns
    -------
    Path
        ``path``; its metadata records the SHA-256 of the weights, checked on load.
    """
    path = Path(path)
    if path.suffix.lower() != ".npz":
        raise UsageError(f"-o {path}: a model file must end in .npz")
    arrays = _arrays(net)
    meta = dict(net.meta, weights_sha256=_digest(arrays))
    with atomic_write(path) as tmp, open(tmp, "wb") as fh:
        np.savez(fh, meta=np.array(json.dumps(meta)), **arrays)
    return path


def load_model(path: str | Path | None = None, *, geometry: Geometry | None = None) -> MLP:
    """Read a model file, check its integrity and (if given) its geometry.

    Parameters
    ----------
    path : str or Path, optional
        A ``.npz`` written by ``save_model``; None gives the bundled default.
    geometry : Geometry, optional
        When given, the model must have been trained on it (same fingerprint).

    Returns
    -------
    MLP

    Raises
    ------
    BadDataError
        A missing, unreadable, pickled or tampered file (weights' SHA-256).
    ModelMismatchError
        A model trained on another geometry.
    """
    path = Path(path) if path is not None else default_model_path()
    if not path.is_file():
        raise BadDataError(f"model {path}: no such file (train one with 'mastic train -o MODEL')")
    try:
        with np.load(path, allow_pickle=False) as npz:
            data = {k: npz[k] for k in npz.files}
    except (OSError, ValueError, EOFError, zipfile.BadZipFile, KeyError) as exc:
        why = "it holds pickled objects, which mastic never loads" if "pickle" in str(exc) else exc
        raise BadDataError(f"model {path}: not a readable mastic model ({why})") from None
    try:
        meta = json.loads(str(data.pop("meta")))
        hidden = tuple(int(h) for h in meta["hidden"])
        if meta.get("format") != FORMAT:
            raise ValueError(f"format {meta.get('format')!r}, expected {FORMAT!r}")
        n_layers = len(hidden) + 1
        W = [np.asarray(data[f"W{i}"], dtype=float) for i in range(n_layers)]
        b = [np.asarray(data[f"b{i}"], dtype=float) for i in range(n_layers)]
        for (n_in, n_out), Wl, bl in zip(_shapes(hidden), W, b, strict=True):
            if Wl.shape != (n_in, n_out) or bl.shape != (n_out,):
                raise ValueError(f"weight shape {Wl.shape}, expected {(n_in, n_out)}")
        scalers = [
            np.asarray(data[k], dtype=float).reshape(6)
            for k in ("x_mean", "x_scale", "y_mean", "y_scale")
        ]
    except (KeyError, ValueError, TypeError, json.JSONDecodeError) as exc:
        raise BadDataError(f"model {path}: malformed model file ({exc})") from None
    arrays = {k: v for k, v in data.items()}
    if _digest(arrays) != meta.get("weights_sha256"):
        raise BadDataError(f"model {path}: weights do not match their checksum (file altered)")
    if geometry is not None:
        fp = (meta.get("geometry") or {}).get("fingerprint")
        if fp != geometry.fingerprint:
            raise ModelMismatchError(
                f"model {path}: trained for geometry {fp} "
                f"({(meta.get('geometry') or {}).get('name')!r}), but the geometry in use is "
                f"{geometry.fingerprint} ({geometry.path}); train one with "
                "'mastic train --config ...'"
            )
    meta["path"] = str(path)
    return MLP(W, b, *scalers, meta)
