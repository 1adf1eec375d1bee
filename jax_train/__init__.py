"""Training and export of the learned BSSRDF (Vicini et al. 2019).

One job per module; the imports run one way (tests/python/test_package.py):

* the networks and their data: ``model``, ``data`` (reading ``sss gen-data``
  output), ``synthetic`` (a data set whose answer is known), ``gen_data``
  (running ``sss gen-data`` for a run that names no data set);
* training: ``losses`` (the objectives), ``step`` (optimiser and the jitted
  step), ``checkpoint`` (a run's state on disk), ``warm_start`` (``--init``),
  ``runlog`` (log and plot), ``loop`` (the loop), ``config`` (option settings
  from recipe files, ``configs/``), ``train`` (the training command line);
* the model folder the renderer loads: ``model_folder`` (its layout and
  ``model.json``, read and written), ``onnx_graphs`` (the graphs), ``export``
  (checkpoint to verified model folder, and its command line), ``scale``
  (the scale net added to a model folder);
* ``files`` (atomic writes), ``venv`` (running a script under the project's
  virtualenv).
"""
