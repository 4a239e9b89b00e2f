"""What produced a file: the ``mastic`` metadata of every output and the machine it ran on.

A low module: it imports only the package's version, so the table writers, the
OpenSim writers, the bench and the benchmarks scripts all take their metadata
from here.
"""

from __future__ import annotations

import datetime as _dt
import os
import platform
from pathlib import Path

import numpy as np

from . import __version__


def python_version() -> str:
    """Return the running Python's version, e.g. ``"3.11.9"``."""
    return platform.python_version()


def platform_name() -> str:
    """Return the operating system and architecture, as ``platform.platform()`` spells them."""
    return platform.platform()


def provenance(command: str, options: dict, *, geometry=None, **settings) -> dict:
    """Build the ``mastic`` metadata of an output (docs/formats.md).

    Parameters
    ----------
    command : str
        The command (stage) that wrote the output, e.g. ``"ik"``.
    options : dict
        Its options as given; ``Path`` values are recorded as strings.
    geometry : Geometry, optional
        The platform used; its ``metadata()`` (name, fingerprint) is recorded.
    **settings
        Anything else worth keeping (solver settings, network, ...), stored as given.

    Returns
    -------
    dict
        JSON-ready except for numpy values and paths (see ``json_default``).
    """
    meta = {
        "tool": "mastic",
        "version": __version__,
        "command": command,
        "options": {k: (str(v) if isinstance(v, Path) else v) for k, v in options.items()},
        "created_utc": _dt.datetime.now(_dt.UTC).isoformat(timespec="seconds"),
        "python": python_version(),
        "platform": platform_name(),
        "numpy": np.__version__,
    }
    if geometry is not None:
        meta["geometry"] = geometry.metadata()
    meta.update(settings)
    return meta


def machine_info() -> dict:
    """Describe the machine a measurement ran on, for the bench and the benchmarks.

    Returns
    -------
    dict
        ``platform``, ``processor``, ``cpus`` (logical cores), ``python``, the
        versions of numpy, scipy and scikit-learn, ``cpu`` (the model name, on
        Linux) and ``blas`` (the thread pools threadpoolctl sees), when known.
    """
    import scipy
    import sklearn

    info = {
        "platform": platform_name(),
        "processor": platform.processor() or platform.machine(),
        "cpus": os.cpu_count(),
        "python": python_version(),
        "numpy": np.__version__,
        "scipy": scipy.__version__,
        "scikit-learn": sklearn.__version__,
    }
    cpu = _cpu_model()
    if cpu:
        info["cpu"] = cpu
    try:
        from threadpoolctl import threadpool_info

        info["blas"] = [
            {k: p.get(k) for k in ("internal_api", "version", "num_threads")}
            for p in threadpool_info()
        ]
    except ImportError:
        pass
    return info


def _cpu_model() -> str | None:
    """Return the processor's model name from ``/proc/cpuinfo`` (None off Linux)."""
    try:
        with open("/proc/cpuinfo") as fh:
            for line in fh:
                if line.startswith("model name"):
                    return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return None


def json_default(value):
    """Turn what ``json.dumps`` cannot write into JSON: numpy scalars and arrays, paths.

    Parameters
    ----------
    value : object
        The value ``json.dumps`` met.

    Returns
    -------
    int, float, bool, list or str
        Its plain-Python equivalent.

    Raises
    ------
    TypeError
        For any other type, as ``json.dumps`` expects.
    """
    if isinstance(value, np.generic):
        return value.item()
    if isinstance(value, np.ndarray):
        return value.tolist()
    if isinstance(value, Path):
        return str(value)
    raise TypeError(f"not JSON serialisable: {type(value).__name__}")
