"""Networks, loss and optimiser of jax_train (no data set, no training loop)."""

from __future__ import annotations

import sys
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
import optax
import pytest

sys.path.insert(0, str(Path(__file__).resolve().parents[2]))

from jax_train import data as data_lib  # noqa: E402
from jax_train import losses as losses_lib  # noqa: E402
from jax_train import model as model_lib  # noqa: E402
from jax_train import step as step_lib  # noqa: E402


@pytest.fixture(scope="module")
def params():
    return model_lib.init_params(0)


def test_default_sizes_are_the_authors(params):
    shapes = {k: v.shape for k, v in model_lib.named_arrays(params).items()}
    assert shapes == {
        "feature_net.0.weight": (23, 64), "feature_net.0.bias": (64,),
        "feature_net.1.weight": (64, 64), "feature_net.1.bias": (64,),
        "feature_net.2.weight": (64, 64), "feature_net.2.bias": (64,),
        "absorption_net.0.weight": (64, 32), "absorption_net.0.bias": (32,),
        "absorption_net.1.weight": (32, 1), "absorption_net.1.bias": (1,),
        "decoder.0.weight": (68, 64), "decoder.0.bias": (64,),
        "decoder.1.weight": (64, 64), "decoder.1.bias": (64,),
        "decoder.2.weight": (64, 64), "decoder.2.bias": (64,),
        "decoder.3.weight": (64, 3), "decoder.3.bias": (3,),
        "encoder.0.weight": (67, 64), "encoder.0.bias": (64,),
        "encoder.1.weight": (64, 64), "encoder.1.bias": (64,),
        "encoder.2.weight": (64, 64), "encoder.2.bias": (64,),
        "encoder.3.weight": (64, 8), "encoder.3.bias": (8,),
    }  # fmt: skip
    # The paper's "~153 KiB of weights" (Sec. 5): 38 092 float32 = 149 KiB.
    assert model_lib.num_parameters(params) == 38_092
    assert all(v.dtype == np.float32 for v in model_lib.named_arrays(params).values())


def test_network_output_shapes_and_ranges(params):
    b = 7
    x = jax.random.normal(jax.random.key(1), (b, 23))
    latent = model_lib.feature_net(params, x)
    assert latent.shape == (b, 64) and bool(jnp.all(latent >= 0))
    absorption = model_lib.absorption_net(params, latent)
    assert absorption.shape == (b, 1) and bool(jnp.all((absorption >= 0) & (absorption <= 1)))
    z = jax.random.normal(jax.random.key(2), (b, 4))
    assert model_lib.decoder(params, latent, z).shape == (b, 3)
    mean, log_variance = model_lib.encoder(params, jnp.ones((b, 3)), latent)
    assert mean.shape == (b, 4) and log_variance.shape == (b, 4)


def test_configurable_widths_and_depths():
    config = model_lib.ModelConfig(
        feature_widths=(32, 16),
        absorption_widths=(8, 8),
        decoder_widths=(24,),
        encoder_widths=(12, 12),
        latent_dim=2,
    )
    params = model_lib.init_params(0, config)
    assert [layer.weight.shape for layer in params["feature_net"]] == [(23, 32), (32, 16)]
    assert [layer.weight.shape for layer in params["absorption_net"]] == [(16, 8), (8, 8), (8, 1)]
    assert [layer.weight.shape for layer in params["decoder"]] == [(18, 24), (24, 3)]
    assert [layer.weight.shape for layer in params["encoder"]] == [(19, 12), (12, 12), (12, 4)]
    latent = model_lib.feature_net(params, jnp.zeros((5, 23)))
    assert model_lib.decoder(params, latent, jnp.zeros((5, 2))).shape == (5, 3)
    assert config.activations()["absorption_net"] == ("relu", "relu", "sigmoid")
    assert model_lib.ModelConfig.from_json(config.to_json()) == config


def test_widen_keeps_the_functions_and_lets_the_new_units_learn(params):
    wide, config = model_lib.widen(params, model_lib.ModelConfig(), 96, seed=3)
    assert config.feature_widths == (96, 96, 64) and config.decoder_widths == (96, 96, 96)
    # Shapes agree with the widened config (from_named_arrays checks every one).
    model_lib.from_named_arrays(model_lib.named_arrays(wide), config)
    assert wide["absorption_net"] is params["absorption_net"] and wide["encoder"] is params["encoder"]
    x = jax.random.normal(jax.random.key(4), (9, 23))
    z = jax.random.normal(jax.random.key(5), (9, 4))
    latent, wide_latent = model_lib.feature_net(params, x), model_lib.feature_net(wide, x)
    np.testing.assert_allclose(wide_latent, latent, rtol=0, atol=1e-5)
    np.testing.assert_allclose(model_lib.decoder(wide, wide_latent, z), model_lib.decoder(params, latent, z),
                               rtol=0, atol=1e-5)

    def total(p):
        return jnp.sum(model_lib.decoder(p, model_lib.feature_net(p, x), z))

    grads = jax.grad(total)(wide)
    # The new units' outgoing weights (rows 64..95 of the next layer) get gradients.
    assert float(jnp.abs(grads["decoder"][3].weight[64:]).max()) > 0
    assert float(jnp.abs(grads["feature_net"][2].weight[64:]).max()) > 0
    with pytest.raises(ValueError, match="cannot widen to 32"):
        model_lib.widen(params, model_lib.ModelConfig(), 32)


def test_glorot_uniform_init_is_deterministic(params):
    again = model_lib.named_arrays(model_lib.init_params(0))
    for name, value in model_lib.named_arrays(params).items():
        np.testing.assert_array_equal(value, again[name])
        if name.endswith(".bias"):
            assert not value.any()
        else:
            limit = np.sqrt(6.0 / sum(value.shape))
            assert np.abs(value).max() <= limit
            assert np.abs(value).max() > 0.9 * limit  # spans the interval
    other = model_lib.named_arrays(model_lib.init_params(1))
    assert not np.array_equal(other["decoder.0.weight"], again["decoder.0.weight"])


def test_named_arrays_round_trip_and_shape_check(params):
    named = model_lib.named_arrays(params)
    back = model_lib.from_named_arrays(named, model_lib.ModelConfig())
    for a, b in zip(jax.tree_util.tree_leaves(back), jax.tree_util.tree_leaves(params)):
        np.testing.assert_array_equal(a, b)
    bad = dict(named, **{"decoder.0.weight": np.zeros((67, 64), np.float32)})
    with pytest.raises(ValueError, match=r"decoder\.0\.weight has shape \(67, 64\)"):
        model_lib.from_named_arrays(bad, model_lib.ModelConfig())


def test_kl_matches_the_closed_form_of_two_gaussians():
    rng = np.random.default_rng(0)
    mean = rng.normal(size=(16, 4))
    log_variance = rng.normal(scale=0.7, size=(16, 4))
    got = np.asarray(losses_lib.kl_divergence(jnp.asarray(mean), jnp.asarray(log_variance)))
    # KL(N(m, S) || N(0, I)) = 1/2 (tr S + m^T m - k - log det S), S diagonal.
    for i in range(16):
        cov = np.diag(np.exp(log_variance[i]))
        want = 0.5 * (np.trace(cov) + mean[i] @ mean[i] - 4 - np.log(np.linalg.det(cov)))
        assert got[i] == pytest.approx(want, rel=1e-5)
    assert np.asarray(losses_lib.kl_divergence(jnp.zeros((3, 4)), jnp.zeros((3, 4)))).tolist() == [
        0,
        0,
        0,
    ]


def test_kl_agrees_with_a_monte_carlo_estimate():
    mean, log_variance = np.array([0.5, -1.0, 0.2, 0.0]), np.array([-0.5, 0.3, 0.0, -1.2])
    std = np.exp(0.5 * log_variance)
    z = mean + std * np.random.default_rng(1).standard_normal((400_000, 4))
    log_q = -0.5 * np.sum(((z - mean) / std) ** 2 + log_variance + np.log(2 * np.pi), axis=1)
    log_p = -0.5 * np.sum(z**2 + np.log(2 * np.pi), axis=1)
    closed = float(
        losses_lib.kl_divergence(jnp.asarray(mean[None]), jnp.asarray(log_variance[None]))[0]
    )
    assert np.mean(log_q - log_p) == pytest.approx(closed, abs=0.01)


def test_loss_is_kl_plus_weighted_mses(params):
    stats = data_lib.Standardization(
        np.zeros(23, np.float32),
        np.ones(23, np.float32),
        np.zeros(3, np.float32),
        np.full(3, 2.0, np.float32),
    )
    rng = np.random.default_rng(0)
    batch = data_lib.Batch(
        rng.normal(size=(32, 23)).astype(np.float32),
        rng.normal(size=(32, 3)).astype(np.float32),
        rng.uniform(size=32).astype(np.float32),
    )
    key = jax.random.key(3)
    loss, m = losses_lib.loss_fn(params, batch, key, stats, losses_lib.LossWeights())
    assert float(loss) == pytest.approx(
        float(m.kl + 100 * m.exit_mse + 5000 * m.absorption_mse), rel=1e-6
    )
    # The absorption term by hand.
    latent = model_lib.feature_net(params, jnp.asarray(batch.features))
    a = np.asarray(model_lib.absorption_net(params, latent))[:, 0]
    assert float(m.absorption_mse) == pytest.approx(np.mean((a - batch.absorption) ** 2), rel=1e-5)
    # Only the KL term with zero weights elsewhere.
    only_kl, m2 = losses_lib.loss_fn(params, batch, key, stats, losses_lib.LossWeights(1.0, 0.0, 0.0))
    assert float(only_kl) == pytest.approx(float(m2.kl))


def test_energy_score_is_the_direct_double_sum():
    rng = np.random.default_rng(2)
    samples, target = rng.normal(size=(5, 4, 3)), rng.normal(size=(5, 3))
    got = np.asarray(losses_lib.energy_score(jnp.asarray(samples), jnp.asarray(target)))
    for i in range(5):
        fit = np.mean([np.linalg.norm(x - target[i]) for x in samples[i]])
        pairs = [np.linalg.norm(a - b) for j, a in enumerate(samples[i]) for k, b in enumerate(samples[i]) if j != k]
        assert got[i] == pytest.approx(fit - 0.5 * np.mean(pairs), rel=1e-5)
    # Point masses on the target score zero, with a finite gradient.
    at = jnp.broadcast_to(jnp.asarray(target)[:, None, :], (5, 4, 3))
    assert np.abs(np.asarray(losses_lib.energy_score(at, jnp.asarray(target)))).max() < 1e-5
    grad = jax.grad(lambda s: losses_lib.energy_score(s, jnp.asarray(target)).sum())(at)
    assert np.isfinite(np.asarray(grad)).all()


def test_energy_score_is_proper_with_the_closed_form_minimum():
    # Y ~ N(0, I3): E ES(P, Y) = 1/2 E|Y - Y'| = 2 / sqrt(pi) for P = N(0, I3), and
    # exceeds it by half the energy distance for any other P (Gneiting and Raftery 2007).
    rng = np.random.default_rng(3)
    rows, m = 40_000, 8
    target = rng.standard_normal((rows, 3))
    scores = {}
    for name, scale, shift in (("true", 1.0, 0.0), ("wide", 1.3, 0.0), ("narrow", 0.7, 0.0), ("shifted", 1.0, 0.3)):
        samples = shift + scale * rng.standard_normal((rows, m, 3))
        s = np.asarray(losses_lib.energy_score(jnp.asarray(samples, jnp.float32), jnp.asarray(target, jnp.float32)))
        scores[name] = (s.mean(), s.std() / np.sqrt(rows))
    mean, se = scores["true"]
    assert abs(mean - 2 / np.sqrt(np.pi)) < 4 * se, (mean, se)
    for name in ("wide", "narrow", "shifted"):
        assert scores[name][0] - mean > 4 * np.hypot(se, scores[name][1]), (name, scores)


def test_config_energy_score_is_the_sum_of_the_exits_scores_with_shared_draws():
    rng = np.random.default_rng(4)
    samples, targets = rng.normal(size=(6, 5, 3)), rng.normal(size=(6, 4, 3))
    count = np.array([4, 1, 3, 4, 2, 4], np.float32)
    targets[1, 1:] = 1e6  # padding rows past the count must not matter
    targets[4, 2:] = np.nan
    got = np.asarray(losses_lib.config_energy_score(jnp.asarray(samples), jnp.asarray(targets), jnp.asarray(count)))
    for c in range(6):
        k = int(count[c])
        per_exit = losses_lib.energy_score(jnp.asarray(np.repeat(samples[c : c + 1], k, 0)), jnp.asarray(targets[c, :k]))
        assert got[c] == pytest.approx(float(np.sum(per_exit)), rel=1e-5)
    # One exit per config is the per-row score.
    one = losses_lib.config_energy_score(jnp.asarray(samples), jnp.asarray(targets[:, :1]), jnp.ones(6))
    np.testing.assert_allclose(one, losses_lib.energy_score(jnp.asarray(samples), jnp.asarray(targets[:, 0])), rtol=1e-6)


def test_config_batch_loss_weights_every_exit_once(params):
    # A batch of whole configs scores each exit against its config's shared draws, and
    # weights absorption errors by exit count: the objective of the same rows batched singly.
    stats = data_lib.Standardization(
        np.zeros(23, np.float32), np.ones(23, np.float32), np.zeros(3, np.float32), np.ones(3, np.float32)
    )
    rng = np.random.default_rng(1)
    count = np.array([3, 1, 2, 3], np.float32)
    exits = rng.normal(size=(4, 3, 3)).astype(np.float32)
    exits[count[:, None] <= np.arange(3)] = 0
    batch = data_lib.ConfigBatch(
        rng.normal(size=(4, 23)).astype(np.float32), exits, count, rng.uniform(size=4).astype(np.float32)
    )
    objective, key = losses_lib.Objective("energy", samples=4), jax.random.key(7)
    loss, m = losses_lib.loss_fn(params, batch, key, stats, losses_lib.LossWeights(exit=10.0), objective, 2)
    latent = model_lib.feature_net(params, jnp.asarray(batch.features))
    absorption = np.asarray(model_lib.absorption_net(params, latent))[:, 0]
    rows = np.repeat(np.arange(4), count.astype(int))  # each config once per exit
    assert float(m.absorption_mse) == pytest.approx(np.mean((absorption[rows] - batch.absorption[rows]) ** 2), rel=1e-5)
    assert float(m.absorption_mae) == pytest.approx(np.mean(np.abs(absorption[rows] - batch.absorption[rows])), rel=1e-5)
    draws = losses_lib.prior_samples(params, latent, jnp.asarray(batch.features[:, :20]), key, 4, stats, 2)
    per_exit = losses_lib.energy_score(draws[rows], jnp.asarray(exits[rows, np.concatenate([np.arange(int(c)) for c in count])]))
    assert float(m.energy_score) == pytest.approx(float(np.mean(per_exit)), rel=1e-5)
    assert float(loss) == pytest.approx(float(10 * m.energy_score + 5000 * m.absorption_mse), rel=1e-6)
    with pytest.raises(ValueError, match="energy objective only"):
        losses_lib.loss_fn(params, batch, key, stats, losses_lib.LossWeights(), losses_lib.Objective("vae"))


def test_energy_loss_is_weighted_score_plus_absorption(params):
    stats = data_lib.Standardization(
        np.zeros(23, np.float32), np.ones(23, np.float32), np.zeros(3, np.float32), np.ones(3, np.float32)
    )
    rng = np.random.default_rng(0)
    batch = data_lib.Batch(
        rng.normal(size=(32, 23)).astype(np.float32),
        rng.normal(size=(32, 3)).astype(np.float32),
        rng.uniform(size=32).astype(np.float32),
    )
    objective = losses_lib.Objective("energy", samples=4)
    key = jax.random.key(3)
    loss, m = losses_lib.loss_fn(params, batch, key, stats, losses_lib.LossWeights(exit=10.0), objective)
    assert float(loss) == pytest.approx(float(10 * m.energy_score + 5000 * m.absorption_mse), rel=1e-6)
    assert float(m.kl) == 0 and np.isnan(float(m.exit_mse))
    # The score is that of 4 prior draws through the decoder, as at render time.
    latent = model_lib.feature_net(params, jnp.asarray(batch.features))
    coefficients = jnp.asarray(batch.features[:, :20])
    draws = losses_lib.prior_samples(params, latent, coefficients, key, 4, stats, 0)
    assert draws.shape == (32, 4, 3)
    want = float(jnp.mean(losses_lib.energy_score(draws, jnp.asarray(batch.exits))))
    assert float(m.energy_score) == pytest.approx(want, rel=1e-6)
    # With surface steps the same draws are stepped in the raw frame, then scored.
    _, stepped = losses_lib.loss_fn(params, batch, key, stats, losses_lib.LossWeights(exit=10.0), objective, 2)
    raw = draws * stats.exit_std + stats.exit_mean
    moved = model_lib.project_to_surface(coefficients[:, None, :], raw, 2)
    want = float(jnp.mean(losses_lib.energy_score(losses_lib.standardize(moved, stats.exit_mean, stats.exit_std),
                                                 jnp.asarray(batch.exits))))  # fmt: skip
    assert float(stepped.energy_score) == pytest.approx(want, rel=1e-5)
    assert abs(float(stepped.energy_score) - float(m.energy_score)) > 1e-3
    with pytest.raises(ValueError, match="unknown objective 'flow'"):
        losses_lib.loss_fn(params, batch, key, stats, losses_lib.LossWeights(), losses_lib.Objective("flow"))


def test_learning_rate_schedule_is_the_authors():
    lr = step_lib.learning_rate_schedule(step_lib.Schedule(lr=2e-4))
    assert float(lr(0)) == pytest.approx(2e-4)
    assert float(lr(99_999)) == pytest.approx(2e-4)
    assert float(lr(100_000)) == pytest.approx(1.6e-4)
    assert float(lr(250_000)) == pytest.approx(2e-4 * 0.64)
    assert float(lr(900_000)) == pytest.approx(2e-4 * 0.8**9)  # 0.134 > 1/8
    assert float(lr(1_000_000)) == pytest.approx(2e-4 / 8)  # 0.8^10 = 0.107: floored
    assert float(lr(10_000_000)) == pytest.approx(2e-4 / 8)


def test_optimizer_is_clip_at_100_then_adam():
    schedule = step_lib.Schedule(lr=1e-3)
    params = {"w": jnp.zeros(4)}
    grads = [{"w": jnp.array([300.0, 400.0, 0.0, 0.0])}, {"w": jnp.array([0.6, -0.8, 0.1, 0.0])}]

    def run(opt):
        state, out = opt.init(params), []
        for g in grads:
            u, state = opt.update(g, state, params)
            out.append(np.asarray(u["w"]))
        return out

    ours = run(step_lib.make_optimizer(schedule))
    reference = run(optax.chain(optax.clip_by_global_norm(100.0), optax.adam(1e-3)))
    unclipped = run(optax.adam(1e-3))
    for a, b in zip(ours, reference):
        np.testing.assert_allclose(a, b, rtol=1e-6)
    # The clipped first gradient (norm 500 -> 100) leaves smaller moments behind.
    assert not np.allclose(ours[1], unclipped[1], rtol=1e-3)


def test_train_step_is_pure_and_lowers_the_loss(params):
    stats = data_lib.Standardization(
        np.zeros(23, np.float32),
        np.ones(23, np.float32),
        np.zeros(3, np.float32),
        np.ones(3, np.float32),
    )
    rng = np.random.default_rng(0)
    batch = data_lib.Batch(
        rng.normal(size=(64, 23)).astype(np.float32),
        rng.normal(size=(64, 3)).astype(np.float32),
        np.full(64, 0.3, np.float32),
    )
    opt = step_lib.make_optimizer(step_lib.Schedule(lr=1e-3))
    step = jax.jit(step_lib.make_train_step(opt, stats, losses_lib.LossWeights()))
    opt_state = opt.init(params)
    key = jax.random.key(0)
    p1, s1, m1 = step(params, opt_state, batch, key)
    p1b, _, m1b = step(params, opt_state, batch, key)
    for a, b in zip(jax.tree_util.tree_leaves(p1), jax.tree_util.tree_leaves(p1b)):
        np.testing.assert_array_equal(a, b)  # same inputs, same outputs
    assert float(m1.grad_norm) > 0
    p, s = p1, s1
    for i in range(30):
        p, s, m = step(p, s, batch, jax.random.key(i))
    assert float(m.loss) < 0.5 * float(m1.loss)


def test_cubic_gradient_is_the_autodiff_gradient():
    rng = np.random.default_rng(4)
    c = jnp.asarray(rng.normal(size=(64, 20)), jnp.float32)
    x = jnp.asarray(rng.normal(size=(64, 3)), jnp.float32)
    value, grad = model_lib.cubic(c, x)
    autodiff = jax.vmap(jax.grad(lambda c, x: model_lib.cubic(c, x)[0], argnums=1))(c, x)
    np.testing.assert_allclose(grad, autodiff, rtol=1e-5, atol=1e-5)
    # c_k times monomial k, one at a time: the order of rust/descriptor/poly.rs.
    p = np.array([0.5, -1.5, 2.0])
    for k, (a, b, e) in enumerate(model_lib.MONOMIAL_EXPONENTS):
        unit = jnp.zeros(20).at[k].set(1.0)
        assert float(model_lib.cubic(unit, jnp.asarray(p))[0]) == pytest.approx(p[0] ** a * p[1] ** b * p[2] ** e)


def test_surface_steps_pull_points_onto_the_unit_sphere():
    # P = |x|^2 - 1: damped Newton moves radially toward radius 1, at most SURFACE_MAX_STEP a step.
    c = jnp.zeros(20).at[0].set(-1.0).at[jnp.array([4, 7, 9])].set(1.0)
    rng = np.random.default_rng(5)
    d = rng.normal(size=(500, 3))
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    x = d * rng.uniform(0.3, 4.0, (500, 1))
    after = np.asarray(model_lib.project_to_surface(c, jnp.asarray(x, jnp.float32), 6))
    np.testing.assert_allclose(np.linalg.norm(after, axis=1), 1.0, atol=1e-3)
    np.testing.assert_allclose(after / np.linalg.norm(after, axis=1, keepdims=True), d, atol=1e-5)
    one = np.asarray(model_lib.project_to_surface(c, jnp.asarray(x, jnp.float32), 1))
    assert np.linalg.norm(one - x, axis=1).max() <= model_lib.SURFACE_MAX_STEP + 1e-5
    assert np.all(np.abs(np.linalg.norm(one, axis=1) - 1) <= np.abs(np.linalg.norm(x, axis=1) - 1) + 1e-6)
    x32 = np.asarray(x, np.float32)
    np.testing.assert_array_equal(model_lib.project_to_surface(c, jnp.asarray(x32), 0), x32)
    # Gradients through the steps stay finite, also for points already on the surface.
    on = jnp.asarray(d, jnp.float32)
    grad = jax.grad(lambda x: model_lib.project_to_surface(c, x, 2).sum())(on)
    assert np.isfinite(np.asarray(grad)).all()
