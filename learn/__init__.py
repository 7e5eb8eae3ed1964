"""learn: the RGB-D autoencoder, the Transformer weight estimator, training and evaluation.

Modules: ``data`` (dataset directories in the agreed format, torch ``Dataset``, split by pile),
``normalize`` (fixed crop/action normalisation), ``config`` (frozen configs and presets), ``models``
(``Autoencoder``, ``Estimator``), ``checkpoint`` (safetensors), ``train`` and ``evaluate`` (CLIs),
``runs`` (loading runs, ``WeightModel``), ``synthetic`` (a synthetic dataset for tests and smoke runs).
"""
