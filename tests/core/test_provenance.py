"""Provenance metadata and machine description (provenance.py)."""

import datetime as dt
import json
import os
import platform
import sys
from pathlib import Path

import numpy as np
import pytest

import masticate_cli
from masticate_cli.provenance import json_default, machine_info, provenance


def test_provenance_records_tool_command_options_and_environment(jaw):
    before = dt.datetime.now(dt.UTC).replace(microsecond=0)
    meta = provenance("mastic ik", {"input": Path("a/b.csv"), "rates": True}, geometry=jaw, k=3)
    after = dt.datetime.now(dt.UTC)
    assert meta["tool"] == "mastic" and meta["version"] == masticate_cli.__version__
    assert meta["command"] == "mastic ik"
    assert meta["options"] == {"input": str(Path("a/b.csv")), "rates": True}
    assert meta["geometry"]["fingerprint"] == jaw.fingerprint
    assert meta["k"] == 3
    assert meta["python"] == sys.version.split()[0]
    assert meta["platform"] == platform.platform() and meta["numpy"] == np.__version__
    assert before <= dt.datetime.fromisoformat(meta["created_utc"]) <= after


def test_provenance_without_geometry_has_no_geometry_key():
    assert "geometry" not in provenance("mastic train", {})


def test_machine_info_describes_this_machine():
    import scipy
    import sklearn

    info = machine_info()
    assert info["cpus"] == os.cpu_count()
    assert info["python"] == platform.python_version()
    assert (info["numpy"], info["scipy"], info["scikit-learn"]) == (
        np.__version__,
        scipy.__version__,
        sklearn.__version__,
    )
    json.dumps(info)  # plain data: it goes into bench.json and the benchmarks' JSON


def test_json_default_writes_numpy_values_and_paths():
    text = json.dumps(
        {"a": np.float64(0.5), "b": np.arange(3), "c": Path("x/y"), "d": np.bool_(True)},
        default=json_default,
    )
    assert json.loads(text) == {"a": 0.5, "b": [0, 1, 2], "c": str(Path("x/y")), "d": True}
    with pytest.raises(TypeError, match="not JSON serialisable: object"):
        json.dumps({"e": object()}, default=json_default)
