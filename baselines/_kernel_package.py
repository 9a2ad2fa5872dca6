"""Registers ``baselines`` as a kernel package (:mod:`ffsm_gym.kernel_cache`); imported first by ``__init__``.

The cached kernels of ``baselines`` then depend on its sources and on ``ffsm_gym``'s, which they inline.
"""

from pathlib import Path

from ffsm_gym.kernel_cache import register_kernel_package

register_kernel_package(Path(__file__).parent)
