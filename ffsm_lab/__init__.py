"""ffsm-lab: the experiments on top of ffsm-gym: evaluation, the paper study, sweeps, reports.

Layers (each imports only those before it): ``ffsm_gym`` (the environment library) <- ``baselines``
(controllers) <- ``agents`` (learned residual policies) <- ``ffsm_lab`` (this package) <- the scripts
``evaluate.py``, ``train.py`` and ``benchmarks/``.
"""
