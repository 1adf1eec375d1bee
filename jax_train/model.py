"""The networks of the learned BSSRDF as plain JAX functions over parameter pytrees.

Four multilayer perceptrons (Vicini et al. 2019, Sec. 4 "Architecture", Fig. 2):

* feature net ``f``: standardised features [B, 23] -> latent features [B, 64];
  3 dense layers of width 64, ReLU after each (the 64 outputs are ReLU outputs).
* absorption net ``a``: latent [B, 64] -> 32 (ReLU) -> 1 (sigmoid): the
  predicted absorption probability of the incident config, in [0, 1].
* decoder ``g`` (the paper's "scatter network"): concat(latent [B, 64],
  z [B, 4]) -> 64 -> 64 -> 64 (ReLU) -> 3, linear: the exit position in the
  scaled incident frame, standardised with the training-set exit statistics.
* encoder ``q`` (training with the VAE objective only): concat(standardised
  exit [B, 3], latent [B, 64]) -> 3 x 64 (ReLU) -> 8, linear, split into mean
  [B, 4] and log-variance [B, 4] of a diagonal Gaussian over z.

Surface steps (``ModelConfig.surface_steps``, no parameters): a sampled exit
is the decoder's output after a few damped Newton steps onto the zero set of
the descriptor P (:func:`project_to_surface`). The tracer's exits lie on
P = 0 exactly; a decoder, a smooth map of a 4D Gaussian, can only put its
samples near that surface. The steps are part of sampling: training takes
its gradients through them, and the renderer applies the same steps before
it projects the exit onto the mesh.

With the default widths the four nets hold 38 092 float32 values, 149 KiB:
the paper's "~153 KiB of weights" (Sec. 5) matches with the encoder included.

Parameters are a dict ``{net_name: (layer, ...)}`` where each layer is a
``Dense`` NamedTuple ``(weight [in, out], bias [out])`` and a layer computes
``y = x @ weight + bias``. A layer is named ``f"{net_name}.{index}"`` (e.g.
``feature_net.0``); :func:`named_arrays` flattens the pytree to
``{"feature_net.0.weight": ..., "feature_net.0.bias": ...}``, the names used in
checkpoints and as the ONNX initializer names of the exported graphs.

Initialisation: Glorot/Xavier uniform weights, U(-l, l) with
l = sqrt(6 / (fan_in + fan_out)), and zero biases: the default of
TensorFlow's dense layers, which the authors' (TensorFlow) implementation
used. The initial parameters depend only on (seed, config).

References:
  Vicini, Koltun, Jakob. A Learned Shape-Adaptive Subsurface Scattering Model.
  ACM TOG 38(4), 127, 2019.
  Glorot, Bengio. Understanding the difficulty of training deep feedforward
  neural networks. AISTATS 2010.
"""

from __future__ import annotations

from typing import Callable, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

#: Number of raw input features: c1..c20, alpha_eff', g, 2 (eta - 1.25).
NUM_FEATURES = 23
#: Leading features that are P's coefficients c1..c20.
NUM_COEFFICIENTS = 20
#: Exit position: 3D point in the scaled incident frame.
EXIT_DIM = 3

#: The four networks, in the order of initialisation and of ``named_arrays``.
NET_NAMES = ("feature_net", "absorption_net", "decoder", "encoder")

#: Activation of each network's last layer; all earlier layers use ReLU.
FINAL_ACTIVATION = {
    "feature_net": "relu",
    "absorption_net": "sigmoid",
    "decoder": "linear",
    "encoder": "linear",
}


def activations(net: str, num_layers: int) -> tuple[str, ...]:
    """Activation after each layer of ``net`` ("relu", "sigmoid" or "linear")."""
    return ("relu",) * (num_layers - 1) + (FINAL_ACTIVATION[net],)


class ModelConfig(NamedTuple):
    """Widths and depths of the networks; the defaults are the authors'.

    Attributes:
      num_features: input features per sample (23).
      feature_widths: output width of each feature-net layer; the last one is
        the latent feature size (64).
      absorption_widths: hidden widths of the absorption net (32); a final
        1-wide sigmoid layer follows.
      decoder_widths: hidden widths of the decoder (3 x 64); a final 3-wide
        linear layer follows.
      encoder_widths: hidden widths of the encoder (3 x 64); a final linear
        layer of width 2 * latent_dim (mean, log-variance) follows.
      latent_dim: dimension of the VAE latent z (4, Sec. 4).
      surface_steps: damped Newton steps that pull each decoder exit onto
        P = 0 (:func:`project_to_surface`); 0, the paper's decoder, leaves
        the exit where the decoder put it. Part of sampling, not a network:
        no parameters, and the renderer applies the same steps.
    """

    num_features: int = NUM_FEATURES
    feature_widths: tuple[int, ...] = (64, 64, 64)
    absorption_widths: tuple[int, ...] = (32,)
    decoder_widths: tuple[int, ...] = (64, 64, 64)
    encoder_widths: tuple[int, ...] = (64, 64, 64)
    latent_dim: int = 4
    surface_steps: int = 0

    @property
    def feature_dim(self) -> int:
        """Size of the latent feature vector (the feature net's output)."""
        return self.feature_widths[-1]

    def layer_sizes(self) -> dict[str, tuple[int, ...]]:
        """Input size followed by each layer's output size, per network."""
        f = self.feature_dim
        return {
            "feature_net": (self.num_features, *self.feature_widths),
            "absorption_net": (f, *self.absorption_widths, 1),
            "decoder": (f + self.latent_dim, *self.decoder_widths, EXIT_DIM),
            "encoder": (EXIT_DIM + f, *self.encoder_widths, 2 * self.latent_dim),
        }

    def activations(self) -> dict[str, tuple[str, ...]]:
        """Activation after each layer, per network ("relu", "sigmoid", "linear")."""
        return {net: activations(net, len(s) - 1) for net, s in self.layer_sizes().items()}

    def to_json(self) -> dict:
        """JSON-serialisable form (tuples become lists)."""
        return {k: list(v) if isinstance(v, tuple) else v for k, v in self._asdict().items()}

    @classmethod
    def from_json(cls, obj: dict) -> "ModelConfig":
        """Inverse of :meth:`to_json`."""
        return cls(**{k: tuple(v) if isinstance(v, list) else v for k, v in obj.items()})


class Dense(NamedTuple):
    """One fully connected layer, ``y = x @ weight + bias``."""

    weight: jax.Array  # [in, out] float32
    bias: jax.Array  # [out] float32


Params = dict[str, tuple[Dense, ...]]

_ACTIVATIONS: dict[str, Callable[[jax.Array], jax.Array]] = {
    "relu": jax.nn.relu,
    "sigmoid": jax.nn.sigmoid,
    "linear": lambda x: x,
}


def init_params(seed: int, config: ModelConfig = ModelConfig()) -> Params:
    """Glorot-uniform weights and zero biases for all four networks.

    The weights are drawn on the host with numpy's PCG64 seeded by ``seed``,
    layer after layer in NET_NAMES order, not with jax.random: XLA on 2 CPU
    cores spends ~5 s compiling fifteen threefry draws, longer than the
    short runs of the tests.

    Args:
      seed: initialisation seed.
      config: network sizes.

    Returns:
      The parameter pytree ``{net_name: (Dense, ...)}``, float32.
    """
    rng = np.random.default_rng(seed)
    sizes = config.layer_sizes()
    params = {}
    for name in NET_NAMES:
        layers = []
        for fan_in, fan_out in zip(sizes[name][:-1], sizes[name][1:]):
            weight = _glorot_uniform(rng, fan_in, fan_out, fan_out)
            layers.append(Dense(jnp.asarray(weight), jnp.zeros((fan_out,), jnp.float32)))
        params[name] = tuple(layers)
    return params


def _glorot_uniform(rng: np.random.Generator, fan_in: int, fan_out: int, columns: int) -> np.ndarray:
    """``columns`` columns of a Glorot-uniform [fan_in, fan_out] weight, float32."""
    limit = np.sqrt(6.0 / (fan_in + fan_out))
    return rng.uniform(-limit, limit, (fan_in, columns)).astype(np.float32)


def widen(
    params: Params, config: ModelConfig, width: int, seed: int = 0
) -> tuple[Params, ModelConfig]:
    """The same model with the feature net's and decoder's hidden layers ``width`` units wide.

    A probe of capacity starting from trained parameters: each new unit gets
    Glorot-uniform incoming weights, a zero bias and zero outgoing weights,
    so the networks compute exactly what they did before, while the outgoing
    weights (and, after one step, the incoming ones) receive gradients. The
    feature net's last layer, the latent features, keeps its width.

    Raises:
      ValueError: ``width`` is narrower than a layer it would widen.
    """
    rng = np.random.default_rng(seed)
    nets = {"feature_net": config.feature_widths[:-1], "decoder": config.decoder_widths}
    if any(width < w for widths in nets.values() for w in widths):
        raise ValueError(f"cannot widen to {width}: the model has hidden layers of {nets}")
    params = dict(params)
    for name, hidden in nets.items():
        layers = [Dense(np.asarray(layer.weight), np.asarray(layer.bias)) for layer in params[name]]
        for i in range(len(hidden)):
            weight, bias = layers[i]
            extra = width - weight.shape[1]
            new_in = _glorot_uniform(rng, weight.shape[0], width, extra)
            new_bias = np.zeros(extra, np.float32)
            layers[i] = Dense(np.concatenate([weight, new_in], 1), np.concatenate([bias, new_bias]))
            # The next layer's new input rows: the new units' outgoing weights.
            nxt = layers[i + 1]
            new_out = np.zeros((extra, nxt.weight.shape[1]), np.float32)
            layers[i + 1] = Dense(np.concatenate([nxt.weight, new_out]), nxt.bias)
        params[name] = tuple(Dense(jnp.asarray(w), jnp.asarray(b)) for w, b in layers)
    widened = config._replace(
        feature_widths=(width,) * len(nets["feature_net"]) + config.feature_widths[-1:],
        decoder_widths=(width,) * len(nets["decoder"]),
    )
    return params, widened


def mlp(layers: tuple[Dense, ...], activations: tuple[str, ...], x: jax.Array) -> jax.Array:
    """Applies dense layers, each followed by its activation.

    Args:
      layers: the layers, in order.
      activations: one activation name per layer.
      x: input, [B, in] float32.

    Returns:
      [B, out] float32.
    """
    for layer, activation in zip(layers, activations, strict=True):
        x = _ACTIVATIONS[activation](x @ layer.weight + layer.bias)
    return x


def feature_net(params: Params, features: jax.Array) -> jax.Array:
    """Latent features from standardised input features.

    Args:
      params: model parameters.
      features: standardised features, [B, 23] float32.

    Returns:
      Latent features, [B, 64] float32 (non-negative: ReLU outputs).
    """
    layers = params["feature_net"]
    return mlp(layers, activations("feature_net", len(layers)), features)


def absorption_net(params: Params, latent: jax.Array) -> jax.Array:
    """Absorption probability of the incident config.

    Args:
      params: model parameters.
      latent: latent features, [B, 64] float32.

    Returns:
      [B, 1] float32 in [0, 1].
    """
    layers = params["absorption_net"]
    return mlp(layers, activations("absorption_net", len(layers)), latent)


def decoder(params: Params, latent: jax.Array, z: jax.Array) -> jax.Array:
    """Standardised exit position from latent features and a latent sample.

    Args:
      params: model parameters.
      latent: latent features, [B, 64] float32.
      z: latent sample, [B, 4] float32 (N(0, I) at render time).

    Returns:
      Exit position standardised with the training exit statistics, [B, 3].
    """
    layers = params["decoder"]
    x = jnp.concatenate([latent, z], axis=-1)  # [B, 68]
    return mlp(layers, activations("decoder", len(layers)), x)


def encoder(params: Params, exits: jax.Array, latent: jax.Array) -> tuple[jax.Array, jax.Array]:
    """Diagonal Gaussian q(z | exit, features).

    Args:
      params: model parameters.
      exits: standardised exit positions, [B, 3] float32.
      latent: latent features, [B, 64] float32.

    Returns:
      (mean, log_variance), each [B, 4] float32.
    """
    layers = params["encoder"]
    x = jnp.concatenate([exits, latent], axis=-1)  # [B, 67]
    out = mlp(layers, activations("encoder", len(layers)), x)
    mean, log_variance = jnp.split(out, 2, axis=-1)
    return mean, log_variance


#: Exponents (of x, y, z) of the monomials of P, in the order of c1..c20
#: (rust/descriptor/poly.rs): by degree, lexicographic within a degree.
MONOMIAL_EXPONENTS = np.array(
    [[0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1], [2, 0, 0], [1, 1, 0], [1, 0, 1], [0, 2, 0], [0, 1, 1], [0, 0, 2],
     [3, 0, 0], [2, 1, 0], [2, 0, 1], [1, 2, 0], [1, 1, 1], [1, 0, 2], [0, 3, 0], [0, 2, 1], [0, 1, 2], [0, 0, 3]]
)
#: The mirror y -> -y of the incident frame: P(x, -y, z) has the coefficients
#: of odd powers of y negated, and the medium scatters it into the mirrored
#: exits (x, -y, z). In the normal-aligned frame the mirrored config is again
#: one of the frame's (c3 = 0, c2 >= 0), so it is an exact symmetry of the
#: data that the networks otherwise learn only approximately. Signs of the
#: 23 raw features (c1..c20, alpha_eff', g, eta) and of the exit.
MIRROR_FEATURE_SIGNS = np.concatenate([(-1.0) ** MONOMIAL_EXPONENTS[:, 1], np.ones(3)]).astype(np.float32)
MIRROR_EXIT_SIGNS = np.array([1.0, -1.0, 1.0], np.float32)
#: Damping of the Newton step, in units of |grad P|^2 (the fit makes
#: |grad P(0)| about 1): keeps the step bounded where grad P vanishes.
SURFACE_DAMPING = 0.1
#: Longest Newton step, in sigma_n: a far-off exit moves toward the surface
#: without jumping across the shape.
SURFACE_MAX_STEP = 1.0
#: Most surface steps a model may take (``rust/inference/model.rs`` refuses more).
MAX_SURFACE_STEPS = 16


def cubic(coefficients: jax.Array, x: jax.Array) -> tuple[jax.Array, jax.Array]:
    """P(x) = sum_k c_k x^e_k and its gradient, in closed form.

    Args:
      coefficients: c1..c20, [..., 20].
      x: points, [..., 3] (broadcast against ``coefficients``).

    Returns:
      (P [...], grad P [..., 3]).
    """
    one, zero = jnp.ones_like(x), jnp.zeros_like(x)
    powers = jnp.stack([one, x, x * x, x * x * x], axis=-2)  # [..., 4, 3]: x^k per axis
    slopes = jnp.stack([zero, one, 2 * x, 3 * x * x], axis=-2)  # d/dx x^k
    e = MONOMIAL_EXPONENTS
    p = [powers[..., e[:, a], a] for a in range(3)]  # [..., 20] each
    d = [slopes[..., e[:, a], a] for a in range(3)]
    value = jnp.sum(coefficients * p[0] * p[1] * p[2], axis=-1)
    grad = jnp.stack(
        [
            jnp.sum(coefficients * d[0] * p[1] * p[2], axis=-1),
            jnp.sum(coefficients * p[0] * d[1] * p[2], axis=-1),
            jnp.sum(coefficients * p[0] * p[1] * d[2], axis=-1),
        ],
        axis=-1,
    )
    return value, grad


def project_to_surface(coefficients: jax.Array, x: jax.Array, steps: int) -> jax.Array:
    """Moves points toward the zero set of P by damped Newton steps.

    Each step is x <- x - P(x) grad P(x) / (|grad P(x)|^2 + SURFACE_DAMPING),
    shortened to at most SURFACE_MAX_STEP. The tracer's exits lie on P = 0;
    a decoder (a smooth map of a 4D Gaussian) spreads its samples around the
    surface instead, and these steps take that spread out.

    Args:
      coefficients: raw c1..c20 of P in the scaled incident frame, [..., 20].
      x: exits in the same frame (units of sigma_n), [..., 3].
      steps: number of steps (0 returns ``x``).

    Returns:
      [..., 3], the same dtype as ``x``.
    """
    for _ in range(steps):
        value, grad = cubic(coefficients, x)
        step = (value / (jnp.sum(grad * grad, axis=-1) + SURFACE_DAMPING))[..., None] * grad
        length = jnp.sqrt(jnp.sum(step * step, axis=-1, keepdims=True) + 1e-12)  # floor: finite gradient at 0
        x = x - step * jnp.minimum(1.0, SURFACE_MAX_STEP / length)
    return x


def named_arrays(params: Params) -> dict[str, np.ndarray]:
    """Flattens parameters to ``{"<net>.<i>.weight"|"<net>.<i>.bias": array}``.

    The order is NET_NAMES, then layer index, weight before bias.
    """
    out = {}
    for name in NET_NAMES:
        for i, layer in enumerate(params[name]):
            out[f"{name}.{i}.weight"] = np.asarray(layer.weight)
            out[f"{name}.{i}.bias"] = np.asarray(layer.bias)
    return out


def from_named_arrays(arrays: dict[str, np.ndarray], config: ModelConfig) -> Params:
    """Inverse of :func:`named_arrays`, checked against the config's shapes.

    Raises:
      ValueError: naming the first missing array or shape mismatch.
    """
    sizes = config.layer_sizes()
    params = {}
    for name in NET_NAMES:
        layers = []
        for i, (fan_in, fan_out) in enumerate(zip(sizes[name][:-1], sizes[name][1:])):
            for part, shape in (("weight", (fan_in, fan_out)), ("bias", (fan_out,))):
                key = f"{name}.{i}.{part}"
                if key not in arrays:
                    raise ValueError(f"parameter {key} missing (expected shape {shape})")
                if tuple(arrays[key].shape) != shape:
                    raise ValueError(
                        f"parameter {key} has shape {tuple(arrays[key].shape)}; "
                        f"the model config expects {shape}"
                    )
            layers.append(
                Dense(
                    jnp.asarray(arrays[f"{name}.{i}.weight"], jnp.float32),
                    jnp.asarray(arrays[f"{name}.{i}.bias"], jnp.float32),
                )
            )
        params[name] = tuple(layers)
    return params


def num_parameters(params: Params) -> int:
    """Total number of scalar parameters."""
    return sum(int(np.prod(leaf.shape)) for leaf in jax.tree_util.tree_leaves(params))
