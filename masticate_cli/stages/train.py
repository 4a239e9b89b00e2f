"""``mastic train``: workspace samples -> initial-guess network (a plain .npz model)."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import asdict, replace
from pathlib import Path

from ..kinematics.geometry import load_geometry
from ..kinematics.network import check_training, save_model, train, training_settings
from ..options import TrainOptions, resolve
from ..outputs import check_outputs
from ..provenance import provenance
from .report import Report


def run(
    output_path: str | Path,
    options: TrainOptions | None = None,
    *,
    progress: Callable[[int, int, float], None] | None = None,
    **changes,
) -> Report:
    """Workspace samples -> initial-guess network, saved as a plain .npz model.

    Parameters
    ----------
    output_path : path
        The model file (.npz).
    options : TrainOptions, optional
        The settings; ``changes`` override them. Options left None take the
        defaults (``network.DEFAULT_SETTINGS``, what made the bundled model) or,
        with ``paper``, the paper's network (``network.PAPER_SETTINGS``); with
        ``paper``, giving one of them is a usage error.
    progress : callable, optional
        Called as ``progress(done, total, train_mse)`` during the fit.

    Returns
    -------
    Report
        ``summary``: algorithm, hidden sizes, sample counts, fit time (s) and the
        held-out accuracy (mm, deg).
    """
    opts = resolve(TrainOptions, options, changes)
    settings = training_settings(
        paper=opts.paper,
        samples=opts.samples,
        algorithm=opts.algorithm,
        hidden=opts.hidden,
        max_nfev=opts.max_nfev,
    )
    check_training(seed=opts.seed, **settings)  # the ranges, before any file
    # Before minutes of training, not after: a model is a plain .npz, never a config or device.
    check_outputs({"-o": output_path}, inputs=[opts.config], formats={"-o": (".npz",)})
    geometry = load_geometry(opts.config)
    net = train(geometry, seed=opts.seed, progress=progress, **settings)
    net.meta["training"]["paper"] = opts.paper
    used = replace(opts, **settings)  # the settings the run used, defaults filled in
    net.meta["command"] = provenance(
        "mastic train",
        {"output": output_path, **asdict(used) | {"hidden": list(settings["hidden"])}},
    )
    path = save_model(net, output_path)
    tr = net.meta["training"]
    summary = {
        "algorithm": settings["algorithm"],
        "hidden": list(net.hidden),
        "train": tr["train"],
        "held_out": tr["held_out"],
        "dropped": tr["dropped"],
        "fit_time_s": tr["fit_time_s"],
        "accuracy": net.meta["held_out"],
        "paper": opts.paper,
    }
    return Report([path], summary)
