"""The ONNX graphs of a model: the exported functions and their conversion.

The graphs compute what training's networks compute, with the
standardisation inside (``features_fn``, ``decoder_fn``; ``bench/`` and the
export's verification evaluate the same functions in JAX), so the renderer
feeds raw features and reads raw exits.

Initializer names. jax2onnx names captured constants ``const_<n>`` in trace
order, which is neither stable nor meaningful. The graphs are therefore
traced with *tag* arrays (distinct pseudo-random values, one per parameter),
each tag is located among the initializers by exact value, and the
initializer is renamed and refilled with the real parameter, under the names
``model_folder.py`` lists. ``scale.py`` traces its graph the same way.
"""

from __future__ import annotations

from typing import Callable

import jax
import numpy as np

from jax_train import data as data_lib
from jax_train import model as model_lib
from jax_train.losses import standardize
from jax_train.model_folder import GRAPH_NETS, OPSET


class ExportError(RuntimeError):
    """The exported graphs disagree with JAX, or a conversion step failed."""


def graph_params(
    params: model_lib.Params, stats: data_lib.Standardization
) -> dict[str, dict[str, np.ndarray]]:
    """Named arrays of each graph, in the graph's evaluation order.

    Returns:
      ``{"features": {name: array}, "decoder": {name: array}}``, float32.
    """
    named = model_lib.named_arrays(params)
    out = {}
    for graph, nets in GRAPH_NETS.items():
        arrays = {}
        if graph == "features":
            arrays["features.mean"] = stats.feature_mean
            arrays["features.std"] = stats.feature_std
        for net in nets:
            arrays.update({k: v for k, v in named.items() if k.split(".")[0] == net})
        if graph == "decoder":
            arrays["exit.std"] = stats.exit_std
            arrays["exit.mean"] = stats.exit_mean
        out[graph] = {k: np.asarray(v, np.float32) for k, v in arrays.items()}
    return out


def _layers(arrays: dict[str, np.ndarray], net: str) -> tuple[model_lib.Dense, ...]:
    count = sum(1 for k in arrays if k.startswith(f"{net}.") and k.endswith(".weight"))
    return tuple(
        model_lib.Dense(arrays[f"{net}.{i}.weight"], arrays[f"{net}.{i}.bias"])
        for i in range(count)
    )


def features_fn(
    arrays: dict[str, np.ndarray],
) -> Callable[[jax.Array], tuple[jax.Array, jax.Array]]:
    """``features [B, 23] raw -> (latent [B, 64], absorption [B, 1])`` with captured constants."""
    params = {net: _layers(arrays, net) for net in GRAPH_NETS["features"]}

    def fn(features):
        x = standardize(features, arrays["features.mean"], arrays["features.std"])
        latent = model_lib.feature_net(params, x)
        return latent, model_lib.absorption_net(params, latent)

    return fn


def decoder_fn(arrays: dict[str, np.ndarray]) -> Callable[[jax.Array, jax.Array], jax.Array]:
    """``(latent [B, 64], z [B, 4]) -> exit [B, 3]`` in the scaled local frame."""
    params = {"decoder": _layers(arrays, "decoder")}

    def fn(latent, z):
        return model_lib.decoder(params, latent, z) * arrays["exit.std"] + arrays["exit.mean"]

    return fn


def _tags(arrays: dict[str, np.ndarray], seed: int) -> dict[str, np.ndarray]:
    """Distinct pseudo-random stand-ins with the shapes of ``arrays``."""
    rng = np.random.default_rng(seed)
    return {k: (rng.standard_normal(v.shape) + 3.0).astype(np.float32) for k, v in arrays.items()}


def trace_named(
    graph: str,
    fn_of: Callable[[dict[str, np.ndarray]], Callable],
    arrays: dict[str, np.ndarray],
    specs: list[tuple[str, int]],
    inputs: list[str],
    outputs: list[str],
):
    """Traces ``fn_of(arrays)`` with jax2onnx and gives its parameters stable names.

    Args:
      graph: the graph's name (model name ``learned_sss_<graph>``, tag seed).
      fn_of: builds the exported function from named arrays.
      arrays: the graph's named parameters.
      specs: input shapes, (dynamic batch name, width) each.
      inputs, outputs: the graph's input and output names.

    Returns:
      The onnx.ModelProto, with initializers named and shaped as ``arrays``.

    Raises:
      ExportError: if a parameter cannot be located among the initializers.
    """
    import onnx
    from jax2onnx import to_onnx
    from onnx import numpy_helper

    tags = _tags(arrays, seed=sum(map(ord, graph)))
    proto = to_onnx(
        fn_of(tags),
        specs,
        model_name=f"learned_sss_{graph}",
        opset=OPSET,
        input_names=inputs,
        output_names=outputs,
    )

    by_value = {}
    for init in proto.graph.initializer:
        value = numpy_helper.to_array(init)
        if value.dtype == np.float32 and value.size > 0:
            by_value.setdefault((value.size, value.tobytes()), []).append(init)
    for name, tag in tags.items():
        found = by_value.get((tag.size, tag.tobytes()), [])
        if len(found) != 1:
            raise ExportError(
                f"{graph}: parameter {name} {list(tag.shape)} found in {len(found)} ONNX initializers "
                "(expected exactly 1); the jax2onnx graph layout is not what export.py expects"
            )
        init = found[0]
        old = init.name
        init.CopyFrom(numpy_helper.from_array(arrays[name], name=name))
        for node in proto.graph.node:
            for i, inp in enumerate(node.input):
                if inp == old:
                    node.input[i] = name
    proto.producer_name = "learned-sss jax_train/export.py"
    onnx.checker.check_model(proto, full_check=True)
    return proto


def convert(graph: str, arrays: dict[str, np.ndarray], config: model_lib.ModelConfig):
    """One of the VAE's graphs, "features" or "decoder", by :func:`trace_named`."""
    if graph == "features":
        return trace_named(
            graph, features_fn, arrays, [("B", config.num_features)], ["features"], ["latent", "absorption"]
        )
    return trace_named(
        graph, decoder_fn, arrays, [("B", config.feature_dim), ("B", config.latent_dim)], ["latent", "z"], ["exit"]
    )
