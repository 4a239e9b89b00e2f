"""The stages: one module per ``mastic`` command, each a plain function over files.

Every stage module has ``run(<inputs>, <outputs>, options=None, **changes)``: it
checks its options (``<Stage>Options.validate()``, ``options.py``) and output paths
before touching any file, writes its tables atomically with provenance metadata
(``asdict(options)``) and returns a ``Report``. Callable from Python without Typer::

    from masticate_cli import stages

    report = stages.fk.run("lengths.parquet", "fk.parquet", guess="previous")
    report.summary["converged"]

Modules: ``ingest``, ``markers``, ``ik``, ``train``, ``fk``, ``bench``, ``harmonics``,
``synth``, ``robot``, ``osim``, ``plot`` (the figures), ``run`` (the whole pipeline),
``calibrate`` (the pointer and the landmarks) and the jaw-motion analysis ``rom``,
``cycles``, ``helical``, ``precision``.
A module is imported on first use, so ``import masticate_cli.stages`` stays light.
"""

from .report import Report

STAGES = (
    "ingest",
    "markers",
    "ik",
    "train",
    "fk",
    "bench",
    "harmonics",
    "synth",
    "robot",
    "osim",
    "plot",
    "run",
    "calibrate",
    "rom",
    "cycles",
    "helical",
    "precision",
)
__all__ = ["STAGES", "Report", *STAGES]


def __getattr__(name: str):
    if name in STAGES:
        from importlib import import_module

        return import_module(f".{name}", __name__)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


def __dir__():
    return sorted(__all__)
