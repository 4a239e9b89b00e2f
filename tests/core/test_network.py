"""The initial-guess network: forward pass, Jacobian, training, model files."""

import itertools
import json
import re

import numpy as np
import pytest

from masticate_cli.errors import BadDataError, ModelMismatchError, UsageError
from masticate_cli.kinematics.fk import solve_fk
from masticate_cli.kinematics.legs import leg_lengths
from masticate_cli.kinematics.network import (
    DEFAULT_SETTINGS,
    MLP,
    PAPER_SETTINGS,
    _init,
    _pack,
    fit_lm_normal,
    load_model,
    normal_equations,
    residuals_and_jacobian,
    save_model,
    train,
    training_settings,
)
from masticate_cli.kinematics.workspace import sample_poses, training_samples
from masticate_cli.resources import default_model_path, paper_model_path

from .conftest import REPO, one_line_error


@pytest.fixture(scope="module")
def small_net(jaw):
    return train(jaw, samples=150, hidden=(5, 4), algorithm="lm", max_nfev=80, seed=1)


@pytest.mark.filterwarnings("ignore::sklearn.exceptions.ConvergenceWarning")
def test_forward_pass_reproduces_scikit_learn_predict():
    from sklearn.neural_network import MLPRegressor

    rng = np.random.default_rng(0)
    z, y = rng.standard_normal((80, 6)), rng.standard_normal((80, 6))
    reg = MLPRegressor(
        hidden_layer_sizes=(15, 20),
        activation="logistic",
        solver="lbfgs",
        max_iter=50,
        random_state=0,
    ).fit(z, y)
    net = MLP(
        list(reg.coefs_),
        list(reg.intercepts_),
        np.zeros(6),
        np.ones(6),
        np.zeros(6),
        np.ones(6),
        {},
    )
    test = rng.standard_normal((500, 6))
    np.testing.assert_allclose(net.forward(test), reg.predict(test), rtol=0, atol=1e-12)


def test_network_jacobian_matches_finite_differences():
    hidden = (4, 3)
    rng = np.random.default_rng(1)
    theta = _init(hidden, rng) + 0.3 * rng.standard_normal(_init(hidden, rng).size)
    z, y = rng.standard_normal((7, 6)), rng.standard_normal((7, 6))
    _, J = residuals_and_jacobian(theta, z, y, hidden)
    h = 1e-6
    fd = np.column_stack(
        [
            (
                residuals_and_jacobian(theta + h * e, z, y, hidden)[0]
                - residuals_and_jacobian(theta - h * e, z, y, hidden)[0]
            )
            / (2 * h)
            for e in np.eye(theta.size)
        ]
    )
    np.testing.assert_allclose(J, fd, rtol=1e-6, atol=1e-8)


def test_pack_and_unpack_are_inverse(small_net):
    from masticate_cli.kinematics.network import _unpack

    theta = _pack(small_net.W, small_net.b)
    W, b = _unpack(theta, small_net.hidden)
    for a, c in zip(W + b, small_net.W + small_net.b, strict=True):
        np.testing.assert_array_equal(a, c)


def test_training_is_seeded_and_reproducible(jaw, small_net):
    again = train(jaw, samples=150, hidden=(5, 4), algorithm="lm", max_nfev=80, seed=1)
    for a, c in zip(again.W, small_net.W, strict=True):
        np.testing.assert_array_equal(a, c)


def test_lm_training_lowers_the_error_below_the_spread(jaw, small_net):
    # Even a tiny, briefly trained net predicts far better than the workspace mean.
    acc = small_net.meta["held_out"]
    X, _, _ = training_samples(jaw, 150, seed=1)
    spread_mm = np.median(np.linalg.norm(X[:, :3] - X[:, :3].mean(0), axis=1)) * 1000
    assert acc["position_mm"]["median"] < spread_mm / 5


def test_lbfgs_alternative_trains(jaw):
    net = train(jaw, samples=60, hidden=(5,), algorithm="lbfgs", seed=0)
    assert net.meta["algorithm"] == "lbfgs" and net.hidden == (5,)
    assert np.isfinite(net.meta["held_out"]["position_mm"]["median"])


def test_model_file_round_trip(jaw, small_net, tmp_path):
    path = save_model(small_net, tmp_path / "m.npz")
    back = load_model(path, geometry=jaw)
    L = leg_lengths(sample_poses(jaw, 10, np.random.default_rng(0)), jaw.skull, jaw.mandible)
    np.testing.assert_array_equal(back.predict(L), small_net.predict(L))
    assert back.meta["geometry"]["fingerprint"] == jaw.fingerprint
    with np.load(path, allow_pickle=False) as npz:  # plain arrays: no pickle needed
        assert "meta" in npz.files


def test_normal_equations_equal_those_of_the_full_jacobian():
    # The chunked J^T J, J^T r against the dense Jacobian (itself checked by finite
    # differences above), over more samples than one chunk holds.
    hidden = (4, 3)
    rng = np.random.default_rng(2)
    theta = _init(hidden, rng) + 0.3 * rng.standard_normal(_init(hidden, rng).size)
    z, y = rng.standard_normal((613, 6)), rng.standard_normal((613, 6))
    r, J = residuals_and_jacobian(theta, z, y, hidden)
    JTJ, g, sse = normal_equations(theta, z, y, hidden, chunk=250)
    np.testing.assert_allclose(JTJ, J.T @ J, rtol=1e-12, atol=1e-10)
    np.testing.assert_allclose(g, J.T @ r, rtol=1e-12, atol=1e-10)
    assert sse == pytest.approx(float(r @ r), rel=1e-12)


def test_lm_normal_fits_a_function_the_network_can_represent():
    # Targets made by a network of the same shape: the fit must reach them far more
    # closely than their spread, and never raise the error (Marquardt rule).
    hidden = (6, 5)
    rng = np.random.default_rng(3)
    z = rng.standard_normal((400, 6))
    W, b = [], []
    for n_in, n_out in ((6, 6), (6, 5), (5, 6)):
        W.append(rng.standard_normal((n_in, n_out)))
        b.append(rng.standard_normal(n_out))
    y = MLP(W, b, np.zeros(6), np.ones(6), np.zeros(6), np.ones(6), {}).forward(z)
    seen = []
    _, _, info = fit_lm_normal(
        z, y, hidden, seed=0, max_iter=150, progress=lambda n, tot, mse: seen.append(mse)
    )
    assert info["train_mse_std"] < 1e-3 * y.var(axis=0).mean()
    assert all(b <= a for a, b in itertools.pairwise(seen))
    assert len(seen) == info["iterations"] and info["iterations"] <= 150


def test_lm_normal_training_is_seeded_and_beats_the_workspace_spread(jaw):
    net = train(jaw, samples=150, hidden=(5, 4), algorithm="lm-normal", max_nfev=30, seed=1)
    again = train(jaw, samples=150, hidden=(5, 4), algorithm="lm-normal", max_nfev=30, seed=1)
    for a, c in zip(again.W, net.W, strict=True):
        np.testing.assert_array_equal(a, c)
    X, _, _ = training_samples(jaw, 150, seed=1)
    spread_mm = np.median(np.linalg.norm(X[:, :3] - X[:, :3].mean(0), axis=1)) * 1000
    assert net.meta["held_out"]["position_mm"]["median"] < spread_mm / 5
    assert net.meta["algorithm"] == "lm-normal" and net.meta["training"]["iterations"] <= 30


def test_paper_settings_are_the_papers_and_refuse_other_network_options():
    assert training_settings(paper=True) == {
        "samples": 500,
        "hidden": (15, 20),
        "algorithm": "lm",
        "max_nfev": 400,
    }
    assert training_settings() == DEFAULT_SETTINGS
    assert training_settings(samples=99, hidden=None)["samples"] == 99
    for option in ("samples", "hidden", "algorithm", "max_nfev"):
        with pytest.raises(UsageError, match=f"^paper fixes {option} ") as err:
            training_settings(paper=True, **{option: PAPER_SETTINGS[option]})
        assert err.value.params == ("paper", option)


@pytest.mark.parametrize(
    "path, settings",
    [(default_model_path(), DEFAULT_SETTINGS), (paper_model_path(), PAPER_SETTINGS)],
    ids=["default", "paper"],
)
def test_bundled_models_were_made_by_their_settings(jaw, path, settings):
    # `make model` / `make model-paper` run `mastic train` with these settings.
    meta = load_model(path, geometry=jaw).meta
    assert meta["hidden"] == list(settings["hidden"])
    assert meta["algorithm"] == settings["algorithm"]
    assert meta["training"]["samples"] == settings["samples"]
    assert meta["training"]["max_nfev"] == settings["max_nfev"]
    assert meta["training"]["seed"] == 0
    assert meta["training"]["paper"] is (settings is PAPER_SETTINGS)
    # Bound: well inside the Newton basin on this platform (several mm, degrees).
    assert meta["held_out"]["position_mm"]["median"] < 0.5
    assert meta["held_out"]["angle_deg"]["median"] < 0.5


def test_default_network_is_more_accurate_than_the_papers(jaw):
    # Fresh workspace poses, neither network has seen them.
    X = sample_poses(jaw, 2000, np.random.default_rng(77))
    L = leg_lengths(X, jaw.skull, jaw.mandible)
    errors = [
        np.abs(load_model(p, geometry=jaw).predict(L) - X).max(1)
        for p in (default_model_path(), paper_model_path())
    ]
    assert np.median(errors[0]) < 0.7 * np.median(errors[1])


@pytest.mark.parametrize(
    "path", [default_model_path(), paper_model_path()], ids=["default", "paper"]
)
def test_bundled_guess_lets_order_3_converge_on_every_new_workspace_pose(jaw, path):
    # Fresh poses (another seed than training); no fallback, so the guess alone does it.
    X = sample_poses(jaw, 2000, np.random.default_rng(2024))
    L = leg_lengths(X, jaw.skull, jaw.mandible)
    guess = load_model(path, geometry=jaw).predict(L)
    err_mm = np.linalg.norm(guess[:, :3] - X[:, :3], axis=1) * 1000
    assert np.median(err_mm) < 0.5
    r = solve_fk(L, jaw.skull, jaw.mandible, guess, order=3, tol=1e-10, fallback=False)
    assert r.converged.all()
    assert np.abs(r.pose - X).max() < 1e-9  # and to the right posture
    assert r.iterations.mean() < 3.5


def test_model_for_another_geometry_is_refused(hexapod):
    with pytest.raises(ModelMismatchError, match="trained for geometry"):
        load_model(None, geometry=hexapod)


def test_truncated_model_is_refused(tmp_path):
    bad = tmp_path / "m.npz"
    bad.write_bytes(default_model_path().read_bytes()[:500])
    with pytest.raises(BadDataError, match="not a readable mastic model"):
        load_model(bad)


def _rewrite(src, dst, change):
    with np.load(src, allow_pickle=False) as npz:
        arrays = {k: npz[k] for k in npz.files}
    change(arrays)
    with open(dst, "wb") as fh:
        np.savez(fh, **arrays)


def test_hand_edited_weights_are_refused(tmp_path):
    bad = tmp_path / "m.npz"
    _rewrite(default_model_path(), bad, lambda a: a.__setitem__("W0", a["W0"] * 1.001))
    with pytest.raises(BadDataError, match="checksum"):
        load_model(bad)


def test_broken_metadata_is_refused(tmp_path):
    bad = tmp_path / "m.npz"
    _rewrite(default_model_path(), bad, lambda a: a.__setitem__("meta", np.array("{not json")))
    with pytest.raises(BadDataError, match="malformed"):
        load_model(bad)
    _rewrite(default_model_path(), bad, lambda a: a.pop("b1"))
    with pytest.raises(BadDataError, match="malformed"):
        load_model(bad)


def test_pickled_object_arrays_are_not_loaded(tmp_path):
    bad = tmp_path / "m.npz"
    with open(bad, "wb") as fh:
        np.savez(fh, meta=np.array([{"x": 1}], dtype=object))
    with pytest.raises(BadDataError, match="pickled objects, which mastic never loads"):
        load_model(bad)


def test_train_command_writes_a_loadable_model(run, jaw, tmp_path):
    out = tmp_path / "model.npz"
    result = run("train", "-o", out, "--samples", "60", "--hidden", "5", "--algorithm", "lbfgs")
    assert result.exit_code == 0, result.stderr
    assert "held-out position error" in result.stdout
    meta = load_model(out, geometry=jaw).meta
    assert meta["command"]["options"]["samples"] == 60


def test_train_command_bad_options_are_exit_2(run, tmp_path):
    one_line_error(run("train", "-o", tmp_path / "m.npz", "--algorithm", "sgd"), 2)
    one_line_error(run("train", "-o", tmp_path / "m.npz", "--hidden", "a,b"), 2)
    one_line_error(run("train", "-o", tmp_path / "m.npz", "--samples", "3"), 2)
    assert not list(tmp_path.iterdir())


@pytest.mark.parametrize(
    "args, words",
    [
        (("--max-nfev", "0"), "--max-nfev must be in 1.."),
        (("--max-nfev", "-5", "--algorithm", "lm"), "--max-nfev must be in 1.."),
        (("--samples", "99999999999999999999"), "--samples must be in 20.."),
        (("--hidden", "99999999999"), "--hidden must be 1 to"),
        (("--samples", "100000", "--algorithm", "lm"), "GB Jacobian"),
        (("-o", "x.csv"), "use .npz"),
        (("--seed", "-1"), "--seed must be a non-negative integer"),
        (("--paper", "--hidden", "30,30"), "--paper fixes --hidden"),
        (("--paper", "--samples", "500"), "--paper fixes --samples"),
    ],
)
def test_train_command_out_of_range_options_are_one_line_exit_2(
    run, tmp_path, monkeypatch, args, words
):
    monkeypatch.chdir(tmp_path)
    line = one_line_error(run("train", "-o", tmp_path / "m.npz", *args), 2)
    assert words in line and "internal error" not in line
    assert not list(tmp_path.iterdir())


def test_train_command_refuses_a_missing_output_folder_before_training(run, tmp_path):
    line = one_line_error(run("train", "-o", tmp_path / "no" / "m.npz"), 1)
    assert "does not exist" in line


def test_fk_refuses_wrong_truncated_and_tampered_models_with_exit_1(run, tmp_path):
    trunc = tmp_path / "t.npz"
    trunc.write_bytes(default_model_path().read_bytes()[:300])
    tampered = tmp_path / "x.npz"
    _rewrite(default_model_path(), tampered, lambda a: a.__setitem__("b0", a["b0"] + 1e-9))
    wrong = tmp_path / "w.npz"
    result = run(
        "train",
        "-o",
        wrong,
        "--samples",
        "40",
        "--hidden",
        "3",
        "--algorithm",
        "lbfgs",
        "--config",
        REPO / "configs" / "hexapod_generic.toml",
    )
    assert result.exit_code == 0
    for model, words in (
        (trunc, "not a readable"),
        (tampered, "checksum"),
        (wrong, "trained for geometry"),
    ):
        line = one_line_error(run("fk", "-o", tmp_path / "fk.parquet", "--model", model), 1)
        assert words in line
    assert not (tmp_path / "fk.parquet").exists()


def test_workspace_samples_stay_in_the_configured_ranges(jaw):
    X, _L, dropped = training_samples(jaw, 300, seed=3)
    assert X.shape == (300, 6) and dropped == {"singular": 0, "length_limits": 0}
    beta = np.rad2deg(X[:, 4])
    assert beta.min() >= -2 and beta.max() <= 35
    # Opening lowers the IP: the most open poses are the lowest ones.
    assert np.corrcoef(beta, X[:, 2])[0, 1] < -0.9


def test_length_limits_drop_samples_and_say_how_many(tmp_path):
    from masticate_cli.kinematics.geometry import parse_geometry
    from masticate_cli.resources import default_config_text

    text = (
        default_config_text()
        .replace(
            "mandible = [-78.84, 48.60, 35.80]",
            "mandible = [-78.84, 48.60, 35.80]\nlength_mm = [28.0, 33.0]",
        )
        .replace(
            "mandible = [-78.84, -48.60, 35.80]",
            "mandible = [-78.84, -48.60, 35.80]\nlength_mm = [28.0, 33.0]",
        )
    )
    text = re.sub(
        r'(name = "(temporalis|masseter)_[lr]"\n.*\nmandible = \[.*\])',
        r"\1\nlength_mm = [1.0, 500.0]",
        text,
    )
    g = parse_geometry(text, origin="limited.toml")
    X, L, dropped = training_samples(g, 200, seed=0)
    assert (L[:, :2] >= 0.028).all() and (L[:, :2] <= 0.033).all()
    np.testing.assert_array_equal(L, leg_lengths(X, g.skull, g.mandible))
    # Replay the draws one sample at a time: what was refused before the 200th kept
    # sample is the count; the kept ones are the samples returned, in order.
    rng, kept, refused = np.random.default_rng(0), [], 0
    while len(kept) < 200:
        for x in sample_poses(g, max(200 - len(kept), 16) * 2, rng):
            lengths = leg_lengths(x[None], g.skull, g.mandible)[0]
            inside = (lengths >= g.length_limits[:, 0]) & (lengths <= g.length_limits[:, 1])
            if not inside.all():
                refused += 1
                continue
            kept.append(x)
            if len(kept) == 200:
                break
    np.testing.assert_array_equal(X, np.array(kept))
    assert refused > 0 and dropped == {"singular": 0, "length_limits": refused}
    # The counts go into the model's metadata as plain JSON integers, and come back.
    net = train(g, samples=40, hidden=(3,), algorithm="lm", max_nfev=5, seed=0)
    expected = training_samples(g, 40, seed=0)[2]
    back = load_model(save_model(net, tmp_path / "m.npz"), geometry=g)
    assert back.meta["training"]["dropped"] == expected
    assert json.loads(json.dumps(expected)) == expected
    assert all(type(v) is int for v in back.meta["training"]["dropped"].values())
    assert back.meta["training"]["dropped"]["length_limits"] > 0


def test_train_help_states_the_defaults_and_the_papers_settings(run):
    text = " ".join(run("train", "--help").stdout.split()).replace("- ", "-")
    d, p = DEFAULT_SETTINGS, PAPER_SETTINGS
    assert f"[default: {d['samples']}; --paper: {p['samples']}]" in text
    assert f"[default: {d['algorithm']}; --paper: {p['algorithm']}]" in text
    hidden = [",".join(map(str, s["hidden"])) for s in (d, p)]
    assert f"[default: {hidden[0]}; --paper: {hidden[1]}]" in text
    assert f"[default: {d['max_nfev']}; --paper: {p['max_nfev']}]" in text
