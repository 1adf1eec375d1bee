"""Training and export of the learned BSSRDF (Vicini et al. 2019).

Modules: ``model`` (the networks), ``data`` (reading ``sss gen-data`` output),
``train`` (the training CLI), ``export`` (ONNX graphs + metadata for Rust).
"""
